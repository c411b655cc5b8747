import math

import numpy as np
import pytest

from companion.sim.offline import simulate
from guidance.frames import direction
from sitl_harness.models.target import TargetTrajectory


def test_angle_model_is_the_papers_discrete_form():
    Ts = 0.5
    traj = TargetTrajectory(np.array([1.0, 2.0, 3.0]), 4.0, Ts,
                            mu_fn=lambda k, t: 0.1 * k, varpi_fn=lambda k, t: 0.2 * t)
    p = np.array([1.0, 2.0, 3.0])
    for k in range(50):
        assert np.allclose(traj.p_at(k), p)
        v = 4.0 * direction(0.1 * k, 0.2 * k * Ts)  # angles at the start of step k, held
        assert np.allclose(traj.v_at(k), v)
        p = p + Ts * v
    assert np.allclose(traj.position(3.25), traj.p_at(6) + 0.25 * traj.v_at(6))


def test_non_finite_angles_are_reported():
    traj = TargetTrajectory(np.zeros(3), 1.0, 0.1,
                            mu_fn=lambda k, t: np.where(k < 10, 0.0, np.nan))
    with pytest.raises(ValueError, match="not finite at k = 10"):
        traj.positions(100)


def test_waypoint_target_flies_the_polyline_and_holds():
    w = [np.array([100.0, 0, 0]), np.array([100.0, 50, 0])]
    traj = TargetTrajectory(np.zeros(3), 10.0, 0.1, waypoints_m=w)
    assert np.allclose(traj.p_at(50), [50.0, 0, 0])
    assert np.allclose(traj.p_at(120), [100.0, 20.0, 0])  # turned the corner at 10 s
    assert np.allclose(traj.p_at(200), [100.0, 50, 0]) and np.allclose(traj.v_at(300), 0.0)
    speeds = [np.linalg.norm(traj.v_at(k)) for k in range(140)]
    assert max(speeds) <= 10.0 + 1e-9 and min(speeds[:140]) > 9.0  # cuts the corner in-step


def test_waypoint_mission_is_intercepted(mission_factory):
    m = mission_factory(p_V=(0, 0, 0), p_G=(200, 0, 50), v_G=8.0, speed=15.0,
                        waypoints=[(200, 200, 50), (0, 200, 80)], Ts=0.05, R=1.0)
    run = simulate(m, record=False).vehicles[0]
    assert run.intercepted and run.time_s >= run.oracle_time_s
    assert math.isfinite(run.path_length_m)
