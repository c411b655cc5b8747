import math

import numpy as np
import pytest

from companion.sim.offline import simulate
from guidance.frames import direction, dot, norm, unit
from guidance.law import Engagement
from guidance.parallel import ParallelNavigation, los_shaping, parallel_velocity, table1_velocity


def _random_geometry(rng, ratio_max=0.95):
    e = unit(rng.normal(size=3))
    v_V = rng.uniform(5, 60)
    v_G = unit(rng.normal(size=3)) * v_V * rng.uniform(0.0, ratio_max)
    return e, v_G, v_V


def test_vector_form_zeroes_los_rates_and_bounds_range_rate(rng):
    for _ in range(5000):
        e, v_G, v_V = _random_geometry(rng)
        v, ok = parallel_velocity(e, v_G, v_V)
        assert ok
        v_rel = v_G - v
        # relative velocity parallel to the LOS: no LOS rotation (eq 6)
        assert norm(v_rel - dot(v_rel, e) * e) < 1e-9 * v_V
        assert math.isclose(norm(v), v_V, rel_tol=1e-12)
        # Theorem 3.1 as corrected: rho_dot <= -(v_V - v_G)
        assert dot(v_rel, e) <= -(v_V - norm(v_G)) + 1e-9


@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_table1_cases_equal_vector_form(rng, case):
    worst = 0.0
    for _ in range(5000):
        e, v_G, v_V = _random_geometry(rng, ratio_max=0.99)
        v_vec, ok_vec = parallel_velocity(e, v_G, v_V)
        signed = -v_V if case in (3, 4) else v_V
        v_lit, ok_lit = table1_velocity(case, e, v_G, signed)
        assert ok_vec and ok_lit
        worst = max(worst, float(norm(v_lit - v_vec)) / v_V)
    assert worst < 1e-12


def test_infeasible_geometry_falls_back_to_pursuit_without_nan(rng):
    e = np.array([1.0, 0.0, 0.0])
    v_G = np.array([0.0, 30.0, 0.0])  # crossing faster than the vehicle
    for case in (None, 1, 2, 3, 4):
        law = ParallelNavigation(case=case)
        cmd = law.command(Engagement(np.zeros(3), np.zeros(3), 100 * e, v_G, np.zeros(3),
                                     20.0, 0.1))
        assert not cmd.feasible and cmd.mode == "pursuit_fallback"
        assert np.all(np.isfinite(cmd.v_cmd))
        assert np.allclose(cmd.v_cmd, 20.0 * e)


def test_shaping_is_zero_on_the_commanded_los_and_limited_otherwise(rng):
    e = unit(np.array([1.0, 2.0, 0.5]))
    v_G = np.array([3.0, -1.0, 0.5])
    assert np.allclose(los_shaping(e, 100.0, v_G, 20.0, e, 0.1), 0.0)
    for _ in range(2000):
        e, v_G, v_V = _random_geometry(rng, 0.8)
        e_c = unit(rng.normal(size=3))
        su = los_shaping(e, rng.uniform(1, 500), v_G, v_V, e_c, 0.1)
        assert abs(dot(su, e)) < 1e-9 * max(1.0, norm(su))  # purely perpendicular
        v, ok = parallel_velocity(e, v_G + su, v_V)
        if norm(su) > 0:
            assert ok
            closing = -dot(v_G - v, e)
            assert closing >= 0.15 * v_V - 1e-9 or closing >= v_V - norm(v_G) - 1e-9


def test_constant_velocity_target_keeps_los_fixed(mission_factory):
    res = simulate(mission_factory(Ts=0.1))
    run = res.vehicles[0]
    assert run.intercepted
    xi = np.array([s.xi_L for s in run.steps])
    th = np.array([s.vartheta_L for s in run.steps])
    # drift only from the strict speed bound of eq 3 (v < v_max by 1e-9 relative)
    assert np.ptp(xi) < 1e-6 and np.ptp(th) < 1e-6
    rates = np.array([[s.xi_L_dot, s.vartheta_L_dot] for s in run.steps])
    assert np.max(np.abs(rates)) < 1e-8
    v_V, v_G = 8.58, 6.49
    assert max(s.rho_dot for s in run.steps) <= -(v_V - v_G) + 1e-9


def test_los_shaping_reaches_commanded_angles(mission_factory):
    xi_c, th_c = math.pi / 3, math.pi / 9
    res = simulate(mission_factory(los_pitch="pi/3", los_yaw="pi/9", Ts=0.1))
    run = res.vehicles[0]
    assert run.intercepted
    e_c = direction(xi_c, th_c)
    errors = [math.degrees(math.acos(np.clip(dot(direction(s.xi_L, s.vartheta_L), e_c), -1, 1)))
              for s in run.steps]
    assert errors[0] > 20.0  # starts well away from the commanded LOS
    assert errors[-1] < 0.5  # and arrives along it
    assert any(s.law_mode.endswith("+shaping") for s in run.steps)


def test_sparse_measurements_and_a_dropout_still_intercept(mission_factory):
    from dataclasses import replace

    from companion.mission.model import MeasurementSpec

    m = mission_factory(p_V=(0, 0, 50), p_G=(400, 300, 120), speed=20.0, v_G=8.0,
                        target_fpa=0.05, target_heading="0.3 + 0.01*t", Ts=0.05, R=1.0)
    sparse = replace(m, target=replace(m.target, measurement=MeasurementSpec(
        rate_hz=5.0, dropouts_s=((5.0, 10.0),))))
    exact = simulate(m).vehicles[0]
    run = simulate(sparse).vehicles[0]
    assert run.intercepted and exact.intercepted
    assert run.time_s == pytest.approx(exact.time_s, rel=0.05)
    # the tracker predicts through the dropout: its position uncertainty only grows
    # there, while before it drops at every 5 Hz sample (a sawtooth)
    def trace(steps):
        return np.array([np.trace(s.target.P[:3, :3]) for s in steps])

    gap = trace([s for s in run.steps if 5.05 < s.t_s < 9.95])
    assert np.all(np.diff(gap) > 0) and gap[-1] > 5 * gap[0]
    before = trace([s for s in run.steps if 1.0 < s.t_s < 4.9])
    assert np.sum(np.diff(before) < 0) >= 15


def test_predictive_option_aims_ahead_of_an_accelerating_target():
    from guidance.parallel import predicted_target_velocity

    e = np.array([1.0, 0.0, 0.0])
    v_G = np.array([0.0, 5.0, 0.0])
    a_G = np.array([0.0, 1.0, 0.0])
    v_eff = predicted_target_velocity(e, 200.0, v_G, a_G, 20.0)
    # t_go from the plain course: 200 / sqrt(20^2 - 5^2) = 10.3 s, refined with v_eff
    assert 4.0 < (v_eff - v_G)[1] < 6.0 and abs(v_eff[0]) < 1e-12
    assert np.allclose(predicted_target_velocity(e, 200.0, v_G, np.zeros(3), 20.0), v_G)
    # a target that accelerates too hard for a collision course: no prediction
    assert np.allclose(predicted_target_velocity(e, 200.0, np.array([0, 19.9, 0.0]),
                                                 np.array([0, 5.0, 0]), 20.0),
                       [0, 19.9, 0.0])
