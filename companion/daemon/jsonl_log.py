"""The daemon's flight log: JSON lines, one record per step and per event.

Logging never takes the flight down (issue 14): a write that fails (a full disk,
``OSError: [Errno 28]``; an I/O error) is caught and counted, the log says so once
through ``on_degraded`` (the daemon makes it an event and a STATUSTEXT) and the flight
goes on; the records of the next ``RETRY_INTERVAL_S`` are dropped (counted) and then
writing is tried again.

What is bounded, and why:

- **Every line is complete.** Each record is one ``os.write`` of the whole line (no
  user-space buffer: a SIGKILL loses nothing that was written, and the kernel holds at
  most the last line partly); a write cut short by an error leaves a partial line,
  which is truncated away before the next write and on :meth:`JsonlLog.close`, so the
  file is always whole lines. (A character device such as ``/dev/full`` cannot be
  truncated; nothing is kept there anyway.)
- **Size**: at most ``max_bytes`` (``DEFAULT_MAX_BYTES``, 256 MiB: about 10 hours of
  50 Hz records of ~500 bytes). Records past ``max_bytes - SUMMARY_RESERVE_BYTES`` are
  dropped and counted, so the summary still fits.
- **Free space**: the filesystem's free space is read (``shutil.disk_usage``) at most
  once per ``FREE_CHECK_INTERVAL_S`` of the caller's clock; below ``min_free_bytes``
  (``DEFAULT_MIN_FREE_BYTES``, 64 MiB) step and event records are dropped and counted
  until a later check finds room again: the log never eats the last of a disk that the
  autopilot link's tlog and the system share.
- **The summary is written last** (:meth:`JsonlLog.write_summary`), whenever the disk
  takes it: past the free-space floor too (it is one line of a few kB, within the
  reserve), never past ``max_bytes``.

Counters (:meth:`JsonlLog.counters`, the run report's ``log_errors``,
``log_dropped``, ``log_bytes``): failed writes, records not written (failed, over the
size bound, below the floor, or while degraded), bytes of complete lines. Numbers are
plain floats (non-finite ones ``null``); vectors are lists in ENU unless the key says
``_ned``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["DEFAULT_MAX_BYTES", "DEFAULT_MIN_FREE_BYTES", "FREE_CHECK_INTERVAL_S",
           "RETRY_INTERVAL_S", "SUMMARY_RESERVE_BYTES", "JsonlLog"]

DEFAULT_MAX_BYTES = 256 * 2**20
DEFAULT_MIN_FREE_BYTES = 64 * 2**20
SUMMARY_RESERVE_BYTES = 64 * 2**10  # kept for the summary line below max_bytes
FREE_CHECK_INTERVAL_S = 1.0  # the free space is read at most this often
RETRY_INTERVAL_S = 1.0  # after a failed write, records are dropped this long


def _plain(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return [_plain(v) for v in x.tolist()]
    if isinstance(x, np.floating | float):
        f = float(x)
        return f if math.isfinite(f) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    return x


class JsonlLog:
    """A JSON-lines file that degrades, never raises, once open (see the module doc).

    Opening it (the constructor) raises ``OSError`` as ``open`` does: that happens
    before anything is sent to a vehicle. ``on_degraded(text)`` is called once per
    cause (write error, size bound, free-space floor), never from inside a write
    that could recurse into a failing one."""

    def __init__(self, path: Path, *, max_bytes: int = DEFAULT_MAX_BYTES,
                 min_free_bytes: int = DEFAULT_MIN_FREE_BYTES,
                 on_degraded: Callable[[str], None] | None = None) -> None:
        if max_bytes <= SUMMARY_RESERVE_BYTES:
            raise ValueError(f"max_bytes must exceed {SUMMARY_RESERVE_BYTES}, got {max_bytes}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fd: int | None = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC
                                       | os.O_CLOEXEC, 0o644)
        self.max_bytes, self.min_free_bytes = int(max_bytes), int(min_free_bytes)
        self.on_degraded = on_degraded
        self.records = 0  # lines written whole
        self.errors = 0  # failed writes
        self.dropped = 0  # records not written
        self.size = 0  # bytes of complete lines
        self._partial = False  # a cut-short line follows the last complete one
        self._retry_at_s = -math.inf  # degraded until then
        self._free_checked_s = -math.inf
        self._below_floor = False
        self._told: set[str] = set()

    # ------------------------------------------------------------------ writing
    def write(self, record: dict, now_s: float) -> bool:
        """Append one record at ``now_s`` (the caller's clock); whether it was written."""
        if self._fd is None:
            return False
        if now_s < self._retry_at_s:
            self.dropped += 1
            return False
        if self._floor_reached(now_s):
            self.dropped += 1
            self._tell("floor", "log: disk nearly full, logging paused")
            return False
        data = self._line(record)
        if self.size + len(data) > self.max_bytes - SUMMARY_RESERVE_BYTES:
            self.dropped += 1
            self._tell("size", f"log: size bound {self.max_bytes} B reached")
            return False
        return self._append(data, now_s)

    def write_summary(self, record: dict, now_s: float) -> bool:
        """The last line: written whatever the floor and the retry pause say, within
        ``max_bytes``; whether it was written whole."""
        if self._fd is None:
            return False
        data = self._line(record)
        if self.size + len(data) > self.max_bytes:
            self.dropped += 1
            return False
        return self._append(data, now_s)

    @staticmethod
    def _line(record: dict) -> bytes:
        return (json.dumps(_plain(record), separators=(",", ":")) + "\n").encode()

    def _append(self, data: bytes, now_s: float) -> bool:
        assert self._fd is not None
        if self._partial and not self._repair():
            self.dropped += 1
            return False
        done = 0
        try:
            while done < len(data):  # bounded: each pass writes >= 1 byte or raises
                n = os.write(self._fd, data[done:])
                if n <= 0:
                    raise OSError(f"write returned {n}")
                done += n
        except OSError as exc:
            self.errors += 1
            self.dropped += 1
            self._partial = done > 0
            self._retry_at_s = now_s + RETRY_INTERVAL_S
            self._tell("error", f"log write failed ({exc.strerror or exc}), "
                                "logging degraded, flight goes on")
            return False
        self.size += len(data)
        self.records += 1
        return True

    def _repair(self) -> bool:
        """Cut a partial last line; False if the file cannot be repaired now."""
        assert self._fd is not None
        try:
            os.lseek(self._fd, self.size, os.SEEK_SET)
            with contextlib.suppress(OSError):  # a character device cannot be truncated
                os.ftruncate(self._fd, self.size)
        except OSError:
            return False
        self._partial = False
        return True

    def _floor_reached(self, now_s: float) -> bool:
        if now_s - self._free_checked_s >= FREE_CHECK_INTERVAL_S:
            self._free_checked_s = now_s
            try:
                self._below_floor = shutil.disk_usage(self.path.parent).free < self.min_free_bytes
            except OSError:
                self._below_floor = False  # unknown: the write itself will tell
        return self._below_floor

    def _tell(self, cause: str, text: str) -> None:
        if cause in self._told:
            return
        self._told.add(cause)
        if self.on_degraded is not None:
            with contextlib.suppress(Exception):
                self.on_degraded(text)

    # ------------------------------------------------------------------ reporting
    @property
    def degraded(self) -> bool:
        """Some record was not written."""
        return self.dropped > 0

    def counters(self) -> dict[str, int]:
        """The run report's log counters."""
        return {"log_errors": self.errors, "log_dropped": self.dropped,
                "log_bytes": self.size}

    def close(self) -> None:
        """Cut a partial last line and close; never raises."""
        if self._fd is None:
            return
        if self._partial:
            self._repair()
        with contextlib.suppress(OSError):
            os.close(self._fd)
        self._fd = None
