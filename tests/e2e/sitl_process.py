"""``parnav sitl`` as a subprocess for the end-to-end tests, with a start-up wait sized
for a loaded machine (issue 13: there a ``parnav`` process spent over 20 s importing
before it printed ``ready``)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest
from helpers.sitl import PARNAV, read_until, stop_process

READY_TIMEOUT_S = 150.0


def start_sitl(mission: Path, *args: str) -> subprocess.Popen:
    """``parnav sitl`` after its ``ready`` line (fails the test if it never comes)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([str(PARNAV), "sitl", str(mission), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    seen: list[str] = []
    if not read_until(proc, proc.stderr, "ready", READY_TIMEOUT_S, seen):
        stop_process(proc)
        pytest.fail(f"parnav sitl did not print ready: {seen}")
    assert seen[-1] == "ready"
    return proc
