"""Fixtures shared by every test; helpers live in the ``helpers`` package (tests/helpers).

``tests/unit`` mirrors the packages; ``tests/e2e`` holds the tests that fly over UDP or
start processes (marked ``e2e``: ``pytest -m "not e2e"`` runs the fast part alone).
"""

from __future__ import annotations

import fcntl
import os
import time
from pathlib import Path

import numpy as np
import pytest
from helpers.missions import make_mission
from helpers.sitl import mission_file, rig_factory

__all__ = ["mission_file", "rig_factory"]  # fixtures defined in helpers.sitl

E2E = Path(__file__).resolve().parent / "e2e"


# the longest a real-time flight waits for the others before it flies anyway
REALTIME_WAIT_S = 240.0


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "realtime: flies on the real clock (processes, mavsdk_server): one such "
                   "test at a time across the xdist workers")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if E2E in Path(str(item.path)).parents:
            item.add_marker(pytest.mark.e2e)
            callspec = getattr(item, "callspec", None)
            if callspec is not None and callspec.params.get("backend") == "mavsdk":
                item.add_marker(pytest.mark.realtime)  # talks to a mavsdk_server process


@pytest.fixture(autouse=True)
def _one_real_time_flight_at_a_time(request, tmp_path_factory):
    """Issue 13: a flight on the real clock needs its share of the CPU; four workers on
    two cores flying several at once starved each other. Under xdist a ``realtime``
    test takes a lock file shared by the session's workers (bounded wait: after
    ``REALTIME_WAIT_S`` it flies anyway). Flights on the lock-step clock
    (tests/e2e/virtual_clock.py) do not need it."""
    if (request.node.get_closest_marker("realtime") is None
            or "PYTEST_XDIST_WORKER" not in os.environ):
        yield
        return
    path = tmp_path_factory.getbasetemp().parent / "parnav-realtime.lock"
    with open(path, "a") as f:
        deadline = time.monotonic() + REALTIME_WAIT_S
        held = False
        while not held and time.monotonic() < deadline:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                held = True
            except BlockingIOError:
                time.sleep(0.2)
        try:
            yield
        finally:
            if held:
                fcntl.flock(f, fcntl.LOCK_UN)


@pytest.fixture
def mission_factory():
    return make_mission


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)
