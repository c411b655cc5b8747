"""Synchronous arrival (guidance/arrival.py, mission ``arrival: synchronous``): the
planner's algebra against the closed form, its bounds, and the paper's Example 2, whose
arrival spread falls from two minutes to under one sample time while every vehicle keeps
its commanded approach angles."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from helpers.paths import ROOT

from companion.mission.loader import load_mission
from companion.sim.offline import simulate
from guidance.arrival import (
    ArrivalEntry,
    MeanMotion,
    keeping_speed,
    plan_synchronous,
    time_to_go_s,
)
from guidance.law import Engagement
from guidance.parallel import ParallelNavigation

EX2 = ROOT / "config" / "missions" / "paper" / "example2.yaml"
EX2_SYNC = ROOT / "config" / "missions" / "paper" / "example2_synchronous.yaml"
LAW = ParallelNavigation()


def entry(p_V, p_G, v_G, v_min=0.1, v_max=20.0, Ts=0.1) -> ArrivalEntry:
    eng = Engagement(p_V=np.array(p_V, float), v_V=np.zeros(3), p_G=np.array(p_G, float),
                     v_G=np.array(v_G, float), a_G=np.zeros(3), speed_m_s=v_max, Ts=Ts)
    return ArrivalEntry(LAW, eng, v_min, v_max)


def closed_form_t_go(p_V, p_G, v_G, v) -> float:
    """Parallel navigation's collision triangle (docs/spec/guidance-math.md §3.1)."""
    r = np.subtract(p_G, p_V)
    rho = np.linalg.norm(r)
    e = r / rho
    g_par = float(np.dot(v_G, e))
    g_perp2 = float(np.dot(v_G, v_G)) - g_par**2
    return rho / (math.sqrt(v**2 - g_perp2) - g_par)


def test_time_to_go_matches_the_collision_triangle():
    rng = np.random.default_rng(4)
    for _ in range(50):
        p_V, p_G = rng.uniform(-500, 500, 3), rng.uniform(-500, 500, 3)
        v_G = rng.uniform(-5, 5, 3)
        v = rng.uniform(12, 30)
        t = time_to_go_s(entry(p_V, p_G, v_G, v_max=v), v)
        assert t == pytest.approx(closed_form_t_go(p_V, p_G, v_G, v), rel=1e-9)


class _Opaque:
    """A law that hides its closed form: :func:`keeping_speed` bisects."""

    def __init__(self, law: ParallelNavigation) -> None:
        self.law = law
        self.name = law.name

    def command(self, eng):
        return self.law.command(eng)


def test_the_keeping_speed_in_closed_form_is_the_bisections():
    """The least feasible speed of parallel navigation (``|g_perp|``, with and without
    LOS shaping) is where the bisection over the law's feasibility lands, to its
    resolution; the law is infeasible just below it."""
    rng = np.random.default_rng(9)
    shaped = ParallelNavigation(los_pitch=lambda k, t: 0.3, los_yaw=lambda k, t: -1.0)
    inside = 0
    for i in range(120):
        law = shaped if i % 2 else LAW
        p_V, p_G = rng.uniform(-300, 300, 3), rng.uniform(-300, 300, 3)
        e = entry(p_V, p_G, rng.uniform(-12, 12, 3), v_min=0.5, v_max=15.0)
        closed = keeping_speed(ArrivalEntry(law, e.engagement, 0.5, 15.0))
        bisected = keeping_speed(ArrivalEntry(_Opaque(law), e.engagement, 0.5, 15.0))
        assert closed <= bisected <= closed + 14.5 / 4096 + 1e-9
        if 0.5 < closed < 15.0:
            inside += 1
            # the closed form was taken (the law's check did not send it to bisection)
            assert closed == pytest.approx(law.least_feasible_speed(e.engagement), rel=1e-9)
            below = law.command(dataclasses.replace(e.engagement, speed_m_s=closed * 0.999))
            assert not below.feasible
    assert inside > 30


def test_plan_is_the_latest_of_the_earliest_arrivals():
    """Three vehicles, a crossing target: the common time is the slowest vehicle's best
    time; it flies at v_max, the others solve t_go(v) = T; all predicted equal."""
    v_G = [3.0, -2.0, 0.5]
    es = [entry([0, 0, 0], [400, 300, 50], v_G, v_max=25),
          entry([900, -200, 80], [400, 300, 50], v_G, v_max=18),
          entry([100, 900, 20], [400, 300, 50], v_G, v_max=22)]
    plan = plan_synchronous(es)
    fastest = [closed_form_t_go(e.engagement.p_V, e.engagement.p_G, v_G, e.v_max_m_s)
               for e in es]
    assert plan.feasible
    assert plan.t_common_s == pytest.approx(max(fastest), rel=1e-9)
    slowest = int(np.argmax(fastest))
    assert plan.speeds_m_s[slowest] == es[slowest].v_max_m_s
    for e, v, t in zip(es, plan.speeds_m_s, plan.t_go_s, strict=True):
        assert e.v_min_m_s <= v <= e.v_max_m_s
        assert t == pytest.approx(plan.t_common_s, rel=1e-4)
        # the closed form agrees with the speed the planner chose
        assert closed_form_t_go(e.engagement.p_V, e.engagement.p_G, v_G, v) == pytest.approx(
            plan.t_common_s, rel=1e-4)


def test_a_vehicle_that_cannot_slow_enough_makes_the_plan_infeasible():
    """v_min = 15 m/s 50 m out cannot wait 40 s: it flies at v_min and says so."""
    es = [entry([0, 0, 0], [50, 0, 0], [0, 0, 0], v_min=15, v_max=20),
          entry([800, 0, 0], [50, 0, 0], [0, 0, 0], v_max=20)]
    plan = plan_synchronous(es)
    assert not plan.feasible
    assert plan.speeds_m_s[0] == 15.0 and plan.t_common_s == pytest.approx(750 / 20)


def test_speed_never_drops_below_what_keeps_the_line_of_sight():
    """A fast crossing target: slowing below |g_perp| would make the law infeasible
    (the LOS would rotate); the planner stops at the least feasible speed."""
    es = [entry([0, 0, 0], [60, 0, 0], [0, 12, 0], v_max=30),
          entry([3000, 0, 0], [60, 0, 0], [0, 12, 0], v_max=20)]
    plan = plan_synchronous(es)
    assert plan.speeds_m_s[0] >= 12.0
    assert LAW.command(Engagement(
        p_V=np.zeros(3), v_V=np.zeros(3), p_G=np.array([60.0, 0, 0]),
        v_G=np.array([0.0, 12, 0]), a_G=np.zeros(3), speed_m_s=plan.speeds_m_s[0],
        Ts=0.1)).feasible


def test_mean_motion_is_the_displacement_over_the_window():
    mm = MeanMotion(window_s=2.0)
    v_now = np.array([11.0, 0.0, 0.0])
    out = None
    for k in range(60):  # dithering: +-1.1 m each step around a 1 m/s drift
        t = 0.1 * k
        p = np.array([1.0 * t + (1.1 if k % 2 else 0.0), 0.0, 0.0])
        out = mm.velocity("a", t, p, v_now)
        if t < 1.95:
            assert np.array_equal(out, v_now)  # the window has not filled
    assert abs(out[0] - 1.0) < 0.6  # the drift, not the 11 m/s dither


def test_example2_arrives_together_and_keeps_its_approach_angles():
    independent = simulate(load_mission(EX2), record=False)
    t_ind = [v.time_s for v in independent.vehicles]
    assert all(v.intercepted for v in independent.vehicles)
    assert max(t_ind) - min(t_ind) > 60.0  # about 45, 73 and 161 s

    mission = load_mission(EX2_SYNC)
    sync = simulate(mission, record=True)
    t_sync = [v.time_s for v in sync.vehicles]
    assert all(v.intercepted for v in sync.vehicles)
    assert max(t_sync) - min(t_sync) < mission.sample_time_s, t_sync
    # not earlier than the last vehicle could make it alone
    assert min(t_sync) >= max(t_ind) - 10.0
    for run, spec in zip(sync.vehicles, mission.vehicles, strict=True):
        late = run.steps[-20]
        assert late.xi_L == pytest.approx(spec.guidance.los_pitch(late.k, late.t_s), abs=0.02)
        assert late.vartheta_L == pytest.approx(spec.guidance.los_yaw(late.k, late.t_s),
                                                abs=0.02)
        speeds = [float(np.linalg.norm(s.v_setpoint)) for s in run.steps]
        assert max(speeds) <= spec.limits.v_max_m_s + 1e-9
        assert min(speeds) >= spec.limits.v_min_m_s - 1e-9


def test_a_companions_own_speed_is_its_share_of_the_fleet_plan():
    """A companion computes only its own speed (SynchronousPlanner.own_speed); it is
    the speed the full plan gives that vehicle, for each vehicle in turn."""
    from guidance.arrival import SynchronousPlanner

    v_G = [2.0, 1.0, 0.0]
    es = [entry([0, 0, 0], [300, 200, 40], v_G, v_max=16),
          entry([700, 0, 60], [300, 200, 40], v_G, v_max=15),
          entry([-100, 600, 20], [300, 200, 40], v_G, v_max=14)]
    full = SynchronousPlanner().plan([0, 1, 2], es)
    for i in range(3):
        order = [i] + [j for j in range(3) if j != i]
        own = SynchronousPlanner().own_speed(order, [es[j] for j in order])
        assert own == pytest.approx(full.speeds_m_s[i], rel=1e-5)


def test_a_vehicle_at_the_target_does_not_break_the_plan():
    """Zero range (time to go 0) must not divide by zero: nothing to wait for."""
    from guidance.arrival import SynchronousPlanner

    es = [entry([300, 200, 40], [300, 200, 40], [1, 0, 0]),
          entry([800, 200, 40], [300, 200, 40], [1, 0, 0])]
    plan = plan_synchronous(es)
    assert all(math.isfinite(v) for v in plan.speeds_m_s)
    assert math.isfinite(SynchronousPlanner().own_speed([0, 1], es))
    assert math.isfinite(SynchronousPlanner().own_speed([1, 0], es[::-1]))
