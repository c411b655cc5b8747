"""The guard's candidate score and its batch twin (CONTRIBUTING.md, batch twins):
``obstacles.avoidance.rank_batch`` row by row equals ``_rank_key``'s scalar score,
with and without a side remembered from the last avoidance."""

from __future__ import annotations

import numpy as np
import pytest

from guidance.limits import FlightState
from obstacles.avoidance import Guard, GuardConfig, _rank_key, rank_batch
from obstacles.occupancy import build_map
from obstacles.primitives import Sphere

MAP = build_map([Sphere(np.array([10.0, 0.0, 10.0]), 2.0)], 1.0)


@pytest.mark.parametrize("side", [None, (0.0, 1.0, 0.0)])
def test_rank_batch_is_the_scalar_score_row_by_row(side) -> None:
    rng = np.random.default_rng(7)
    guard = Guard(MAP, GuardConfig(radius_m=1.5))
    guard._side = None if side is None else np.array(side)
    toward = rng.normal(size=3)
    toward /= np.linalg.norm(toward)
    u_prop = rng.normal(size=3)
    u_prop /= np.linalg.norm(u_prop)
    V = rng.normal(scale=8.0, size=(200, 3))
    V[:10] = 0.0  # at rest: the speed floor of both forms
    flights = [FlightState.from_velocity(v) for v in V]
    speed = np.array([f.v_m_s for f in flights])
    batch = rank_batch(np.array([f.velocity for f in flights]), speed, toward, u_prop,
                       guard._side)
    scalar = np.array([_rank_key(guard, toward, u_prop)(f) for f in flights])
    np.testing.assert_allclose(batch, scalar, rtol=1e-12, atol=1e-12)
