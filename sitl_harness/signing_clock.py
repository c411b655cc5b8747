"""The harness's outgoing MAVLink signing timestamps, optionally persisted.

A MAVLink 2 signing timestamp counts 10 us units since 2015-01-01 00:00 UTC, and a
receiver refuses one that is not newer than the last it saw on that stream. Every
timestamp handed out is ``max(now, last + 1)``, so the harness never repeats one
within a run. With a ``state_path``, the floor also survives a restart, even when the
wall clock has stepped back (an NTP correction, a VM restored from a snapshot):

* at start, the file's value + 1 is the floor;
* while running, a value ``RESERVE_S`` ahead of the one in use is written at most once
  a second, so even a crash leaves a floor beyond every timestamp sent;
* at close, the last timestamp is written.

The harness is the vehicle's side, so this is its own small implementation (a real
autopilot's is not the companion's either); ``companion.mavlink.signing`` is the companion's.
The file holds one decimal integer and never the key.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

EPOCH_2015_UNIX_S = 1_420_070_400
UNITS_PER_S = 100_000
RESERVE_S = 2.0
SAVE_PERIOD_S = 1.0


def signing_now(wall_s: float) -> int:
    """The signing timestamp of a Unix time."""
    return max(0, int((wall_s - EPOCH_2015_UNIX_S) * UNITS_PER_S))


class SigningClock:
    """Strictly increasing outgoing timestamps; ``state_path=None`` keeps them in memory."""

    def __init__(self, state_path: str | Path | None = None, *,
                 wall_clock: Callable[[], float] = time.time) -> None:
        self.path = None if state_path is None else Path(state_path).expanduser()
        self._clock = wall_clock
        self.persisted = self._load()
        self.last = max(signing_now(wall_clock()), self.persisted + 1) - 1
        self._saved_until = self.persisted
        self._last_save_s = -float("inf")
        self.save_errors = 0

    def _load(self) -> int:
        if self.path is None:
            return 0
        try:
            return max(0, int(self.path.read_text().strip()))
        except (OSError, ValueError):
            return 0  # no file yet, or unreadable: the wall clock is the floor

    def next(self) -> int:
        """The next timestamp (strictly greater than every earlier one)."""
        self.last = max(signing_now(self._clock()), self.last + 1)
        if self.path is not None and (self.last >= self._saved_until
                                      or time.monotonic() - self._last_save_s
                                      >= SAVE_PERIOD_S):
            self._save(self.last + int(RESERVE_S * UNITS_PER_S))
        return self.last

    def _save(self, value: int) -> None:
        assert self.path is not None
        self._last_save_s = time.monotonic()
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_name(self.path.name + ".tmp")
            tmp.write_text(f"{value}\n")
            os.replace(tmp, self.path)  # atomic: a crash leaves the old or the new value
            self._saved_until = value
        except OSError:
            self.save_errors += 1
            self._saved_until = value  # retried by the once-a-second save, not per packet

    def close(self) -> None:
        """Write the last timestamp handed out (or keep the reserve if none was)."""
        if self.path is not None and self.last > self.persisted:
            self._save(max(self.last, self.persisted))
