"""The machine a benchmark ran on, for every results file (``"machine"`` key)."""

from __future__ import annotations

import datetime as dt
import importlib.metadata
import os
import platform
from typing import Any

import numpy as np


def machine_info(*packages: str) -> dict[str, Any]:
    """Platform, Python, numpy, CPU count, the date, and the versions of ``packages``
    (distribution names; keys with ``-`` spelled ``_``; ``"?"`` if not installed)."""
    info: dict[str, Any] = {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor(),
        "python": platform.python_version(),
        "numpy": np.__version__,
    }
    for pkg in packages:
        try:
            info[pkg.replace("-", "_")] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            info[pkg.replace("-", "_")] = "?"
    info["cpu_count"] = os.cpu_count()
    info["date"] = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
    return info
