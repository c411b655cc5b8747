"""The MAVLink telemetry log (tlog) of a pymavlink link's socket.

What ``mavutil.mavlink_connection(path)`` and mavlogdump read: for every datagram
received or sent, an 8-byte big-endian microsecond Unix time stamp followed by the raw
bytes; flushed at least once a second. The stamps follow the loop's monotonic clock
plus an offset to wall time read once, when the file is opened.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path
from typing import BinaryIO

__all__ = ["TLOG_FLUSH_S", "TlogWriter"]

TLOG_FLUSH_S = 1.0


class TlogWriter:
    """MAVLink telemetry log: ``>Q`` Unix microseconds + raw packet, per datagram."""

    def __init__(self, path: str | Path, now_s: float) -> None:
        self.path = Path(path)
        self._file: BinaryIO | None = self.path.open("wb")
        self._epoch_offset_s = time.time() - now_s  # read once; stamps follow now_s
        self._last_flush_s = now_s

    def write(self, packet: bytes, now_s: float) -> None:
        if self._file is None:
            return
        stamp_us = int((self._epoch_offset_s + now_s) * 1e6)
        self._file.write(struct.pack(">Q", stamp_us) + packet)
        self.maybe_flush(now_s)

    def maybe_flush(self, now_s: float) -> None:
        """Flush when the last flush is at least a second old."""
        if now_s - self._last_flush_s >= TLOG_FLUSH_S:
            self.flush(now_s)

    def flush(self, now_s: float) -> None:
        if self._file is not None:
            self._file.flush()
            self._last_flush_s = now_s

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
