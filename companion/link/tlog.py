"""The MAVLink telemetry log (tlog) of a pymavlink link's socket.

What ``mavutil.mavlink_connection(path)`` and mavlogdump read: for every packet
accepted or sent, an 8-byte big-endian microsecond Unix time stamp followed by the raw
bytes; flushed at least once a second. The stamps follow the loop's monotonic clock
plus an offset to wall time read once, when the file is opened.

Nothing from the network can fill a disk through it (docs/safety.md):

* the shell (:mod:`companion.link.udp_shell`) hands it only the packets the session
  accepted (authenticated on a signed link), never a raw datagram;
* ``max_bytes`` (default :data:`TLOG_MAX_BYTES`, 256 MiB) bounds the file: a record
  that would pass it is dropped and writing stops;
* ``min_free_bytes`` (default :data:`TLOG_MIN_FREE_BYTES`, 64 MiB) is a free-space floor
  of the file system, read with :func:`shutil.disk_usage` at most once per
  :data:`TLOG_DISK_CHECK_S` or per :data:`TLOG_DISK_CHECK_BYTES` written (a bounded
  rate whatever the traffic); below it writing stops;
* an ``OSError`` from a write, flush or close (``ENOSPC``, ``EIO``) is counted in
  :attr:`TlogWriter.errors`, stops writing and never raises into the flight.

After a stop every further record counts in :attr:`TlogWriter.dropped` and
:attr:`TlogWriter.stopped` says why (``None`` while logging).
"""

from __future__ import annotations

import contextlib
import shutil
import struct
import time
from pathlib import Path
from typing import BinaryIO

__all__ = ["TLOG_DISK_CHECK_BYTES", "TLOG_DISK_CHECK_S", "TLOG_FLUSH_S", "TLOG_MAX_BYTES",
           "TLOG_MIN_FREE_BYTES", "TlogWriter"]

TLOG_FLUSH_S = 1.0
TLOG_MAX_BYTES = 256 * 1024 * 1024  # an hour of 50 Hz telemetry both ways is ~40 MiB
TLOG_MIN_FREE_BYTES = 64 * 1024 * 1024  # leave this much free on the log's file system
TLOG_DISK_CHECK_S = 1.0  # shutil.disk_usage at most once a second ...
TLOG_DISK_CHECK_BYTES = 1024 * 1024  # ... or once per MiB written, whichever comes first


class TlogWriter:
    """MAVLink telemetry log: ``>Q`` Unix microseconds + raw packet, per packet.

    Bounded by ``max_bytes`` and a free-space floor ``min_free_bytes`` (module
    docstring); a write error stops it. Opening the file may raise ``OSError`` (before
    any flight); nothing after that does.
    """

    def __init__(self, path: str | Path, now_s: float, *, max_bytes: int = TLOG_MAX_BYTES,
                 min_free_bytes: int = TLOG_MIN_FREE_BYTES) -> None:
        if max_bytes <= 0 or min_free_bytes < 0:
            raise ValueError("max_bytes must be positive and min_free_bytes not negative")
        self.path = Path(path)
        self.max_bytes = int(max_bytes)
        self.min_free_bytes = int(min_free_bytes)
        self._file: BinaryIO | None = self.path.open("wb")
        self._epoch_offset_s = time.time() - now_s  # read once; stamps follow now_s
        self._last_flush_s = now_s
        self.bytes_written = 0
        self.errors = 0  # OSError from a write, flush or close
        self.dropped = 0  # records not written because logging stopped
        self.stopped: str | None = None
        self._check_s = -float("inf")
        self._bytes_at_check = 0

    def write(self, packet: bytes, now_s: float) -> None:
        """Log one packet (never raises: see the class docstring)."""
        if self._file is None or self.stopped is not None:
            self.dropped += 1
            return
        record = struct.pack(">Q", int((self._epoch_offset_s + now_s) * 1e6)) + packet
        if self.bytes_written + len(record) > self.max_bytes:
            self._stop(f"size bound of {self.max_bytes} bytes reached")
            self.dropped += 1
            return
        if self._below_floor(now_s):
            self.dropped += 1
            return
        try:
            self._file.write(record)
        except OSError as exc:
            self._fail(exc)
            self.dropped += 1
            return
        self.bytes_written += len(record)
        self.maybe_flush(now_s)

    def _below_floor(self, now_s: float) -> bool:
        """Read the free space at a bounded rate; stop below the floor."""
        if (now_s - self._check_s < TLOG_DISK_CHECK_S
                and self.bytes_written - self._bytes_at_check < TLOG_DISK_CHECK_BYTES):
            return False
        self._check_s, self._bytes_at_check = now_s, self.bytes_written
        try:
            free = shutil.disk_usage(self.path.parent).free
        except OSError as exc:
            self._fail(exc)
            return True
        if free < self.min_free_bytes:
            self._stop(f"free space {free} bytes is below the floor of "
                       f"{self.min_free_bytes} bytes")
            return True
        return False

    def _fail(self, exc: OSError) -> None:
        self.errors += 1
        self._stop(f"write error: {exc.strerror or exc}", count=False)

    def _stop(self, why: str, *, count: bool = True) -> None:
        if self.stopped is None:
            self.stopped = why
        self._close_file(count=count)

    def _close_file(self, *, count: bool = True) -> None:
        """Close (which flushes what is buffered: may fail on a full disk); an error
        is counted unless it repeats the one that stopped the log."""
        f, self._file = self._file, None
        if f is None:
            return
        try:
            f.close()
        except OSError as exc:
            if count:
                self.errors += 1
                if self.stopped is None:
                    self.stopped = f"write error: {exc.strerror or exc}"
            with contextlib.suppress(OSError):
                f.close()

    def maybe_flush(self, now_s: float) -> None:
        """Flush when the last flush is at least a second old."""
        if now_s - self._last_flush_s >= TLOG_FLUSH_S:
            self.flush(now_s)

    def flush(self, now_s: float) -> None:
        if self._file is None:
            return
        self._last_flush_s = now_s
        try:
            self._file.flush()
        except OSError as exc:
            self._fail(exc)

    def counters(self) -> dict[str, int]:
        """``tlog_errors`` and ``tlog_dropped`` for the link counters."""
        return {"tlog_errors": self.errors, "tlog_dropped": self.dropped}

    def close(self) -> None:
        self._close_file()
