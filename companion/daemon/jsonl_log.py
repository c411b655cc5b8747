"""The daemon's flight log: JSON lines, one record per step and per event.

Written through a line-buffered file object and flushed at least once a second (and
on every event), so a crash leaves a file complete to within the last second. The last
record of a clean exit is the run summary. Numbers are plain floats; vectors are
lists in ENU unless the key says ``_ned``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, TextIO

import numpy as np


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
    def __init__(self, path: Path, flush_interval_s: float = 1.0) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: TextIO | None = self.path.open("w", buffering=1 << 16)
        self._flush_interval_s = flush_interval_s
        self._last_flush_s = -math.inf
        self.records = 0

    def write(self, record: dict, now_s: float, flush: bool = False) -> None:
        if self._fh is None:
            return
        self._fh.write(json.dumps(_plain(record), separators=(",", ":")) + "\n")
        self.records += 1
        if flush or now_s - self._last_flush_s >= self._flush_interval_s:
            self._fh.flush()
            self._last_flush_s = now_s

    def close(self) -> None:
        if self._fh is not None:
            self._fh.flush()
            self._fh.close()
            self._fh = None
