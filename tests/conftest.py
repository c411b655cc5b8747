"""Fixtures shared by every test; helpers live in the ``helpers`` package (tests/helpers).

``tests/unit`` mirrors the packages; ``tests/e2e`` holds the tests that fly over UDP or
start processes (marked ``e2e``: ``pytest -m "not e2e"`` runs the fast part alone).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers.missions import make_mission
from helpers.sitl import mission_file, rig_factory

__all__ = ["mission_file", "rig_factory"]  # fixtures defined in helpers.sitl

E2E = Path(__file__).resolve().parent / "e2e"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if E2E in Path(str(item.path)).parents:
            item.add_marker(pytest.mark.e2e)


@pytest.fixture
def mission_factory():
    return make_mission


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)
