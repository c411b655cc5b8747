"""The two modes in the step (docs/spec/guidance-math.md §14) on a hand-built wall.

Plans here are real :class:`obstacles.planner.Plan` records built from explicit
waypoints (a plan is data); the map is the real FCL map of one box, and the sent steps
are checked against the brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.mission.model import GuidanceSpec
from companion.navigation.path_mode import NavMode, PlanningRule
from companion.navigation.step import NavParams, build_law, nav_step
from estimation.target_estimate import TargetEstimate
from guidance.limits import FlightState, RateLimits
from obstacles.avoidance import Guard, GuardAction, GuardConfig
from obstacles.braking import BrakeModel
from obstacles.brute_force import capsule_hits
from obstacles.occupancy import build_map
from obstacles.planner import Plan, PlanStatus
from obstacles.primitives import Box

R = 1.5  # body 0.5 + margin 1.0
SPEED = 12.0
TS = 0.1
RULE = PlanningRule(replan_hz=2.0, lookahead_s=1.0)
# the wall x = 29..31, y = -20..20, z = 0..60
WALL = build_map([Box(np.array([30.0, 0.0, 30.0]), np.array([2.0, 40.0, 60.0]))], 1.0,
                 bounds_m=np.array([[-10.0, -40.0, 0.0], [80.0, 40.0, 70.0]]))
LIMITS = RateLimits(v_min_m_s=0.5, v_max_m_s=SPEED)


def _params(planning: PlanningRule | None = RULE) -> NavParams:
    return NavParams(law=build_law(GuidanceSpec()), limits=LIMITS, speed_m_s=SPEED, Ts=TS,
                     guard=Guard(WALL, GuardConfig(radius_m=R, detection_range_m=30.0)),
                     planning=planning)


def _target(p: list[float], t_s: float = 0.0) -> TargetEstimate:
    return TargetEstimate(t_s, np.array(p, dtype=float), np.zeros(3), np.zeros(3), None)


def _plan(waypoints: list[list[float]], t_s: float = 0.0,
          status: PlanStatus = PlanStatus.OK) -> Plan:
    pts = np.array(waypoints, dtype=float)
    length = float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
    if status != PlanStatus.OK:
        return Plan(status, pts[:1].copy(), pts[-1].copy(), math.inf, t_s)
    return Plan(status, pts, pts[-1].copy(), length, t_s, length / SPEED)


AROUND = [[0, 0, 30], [30, 25, 30], [60, 0, 30]]  # round the wall's +y end (free at R)
P0 = np.array([0.0, 0.0, 30.0])
FLIGHT = FlightState.from_velocity(np.array([SPEED, 0.0, 0.0]))


def _sent_is_free(p: np.ndarray, v: np.ndarray) -> bool:
    return not capsule_hits(p, p + TS * v, R, WALL.occupied_boxes)


def test_free_line_of_sight_flies_the_laws_command() -> None:
    """Behind the wall, the segment to the target clear: PARALLEL, and the setpoint is
    the one the step without a planner sends (the law's command, same limits, guard)."""
    p = np.array([40.0, 0.0, 30.0])
    target = _target([70.0, 5.0, 30.0])
    with_plan = nav_step(0, 0.0, p, FLIGHT, target, _params(), plan=_plan(AROUND))
    without = nav_step(0, 0.0, p, FLIGHT, target, _params(None))
    assert with_plan.nav_mode == NavMode.PARALLEL
    np.testing.assert_array_equal(with_plan.v_cmd, without.v_cmd)
    np.testing.assert_array_equal(with_plan.v_setpoint, without.v_setpoint)
    assert with_plan.plan_status == "ok" and without.plan_status is None


def test_blocked_with_a_plan_follows_the_look_ahead_point() -> None:
    """Wall across the line of sight, fresh OK plan: PATH, commanded at the mission speed
    toward the point ``max(speed * lookahead_s, 2 R)`` = 12 m along the plan."""
    plan = _plan(AROUND)
    s = nav_step(0, 0.0, P0, FLIGHT, _target([60.0, 0.0, 30.0]), _params(), plan=plan)
    assert s.nav_mode == NavMode.PATH and s.plan is plan
    look = plan.lookahead_point(P0, 12.0)
    assert np.linalg.norm(look - P0) == pytest.approx(12.0)
    expect = SPEED * (look - P0) / np.linalg.norm(look - P0)
    np.testing.assert_allclose(s.v_cmd, expect, atol=1e-9)
    np.testing.assert_allclose(s.v_setpoint, expect, atol=1e-9)  # free, unlimited turns
    assert s.guard_action == GuardAction.CLEAR
    # the law alone would have flown straight at the wall
    law = nav_step(0, 0.0, P0, FLIGHT, _target([60.0, 0.0, 30.0]), _params(None))
    assert law.nav_mode == NavMode.PARALLEL and law.v_cmd[1] == pytest.approx(0.0)


def test_blocked_without_a_plan_brakes() -> None:
    s = nav_step(0, 0.0, P0, FLIGHT, _target([60.0, 0.0, 30.0]), _params(), plan=None)
    assert s.nav_mode == NavMode.BRAKE and s.plan_status is None
    np.testing.assert_array_equal(s.v_cmd, np.zeros(3))
    assert np.linalg.norm(s.v_setpoint) == pytest.approx(LIMITS.v_min_m_s)


def test_a_stale_plan_is_not_followed() -> None:
    """``3 / replan_hz`` = 1.5 s old: still followed; older: BRAKE."""
    target = _target([60.0, 0.0, 30.0], 10.0)
    fresh = nav_step(0, 10.0, P0, FLIGHT, target, _params(), plan=_plan(AROUND, t_s=8.5))
    stale = nav_step(0, 10.0, P0, FLIGHT, target, _params(), plan=_plan(AROUND, t_s=8.4))
    assert fresh.nav_mode == NavMode.PATH
    assert stale.nav_mode == NavMode.BRAKE
    assert np.linalg.norm(stale.v_setpoint) == pytest.approx(LIMITS.v_min_m_s)


def test_a_proven_no_path_hands_back_to_the_law_and_the_guard() -> None:
    """A fresh plan that is not OK (the planner proved no path): the law's command
    through the reactive guard, as without a planner, not a brake at the start."""
    plan = _plan(AROUND, status=PlanStatus.NO_PATH)
    s = nav_step(0, 0.0, P0, FLIGHT, _target([60.0, 0.0, 30.0]), _params(), plan=plan)
    law = nav_step(0, 0.0, P0, FLIGHT, _target([60.0, 0.0, 30.0]), _params(None))
    assert s.nav_mode == NavMode.PARALLEL and s.plan_status == "no path"
    np.testing.assert_array_equal(s.v_setpoint, law.v_setpoint)


def test_the_guard_still_refuses_a_colliding_path_command() -> None:
    """A plan straight through the wall (a bad plan): the PATH command is turned away by
    the guard, the last stage, and the step sent is free by brute force."""
    bad = _plan([[0, 0, 30], [60, 0, 30]])
    p = np.array([26.4, 0.0, 30.0])  # the occupied cells start at x = 28 (closed sets)
    s = nav_step(0, 0.0, p, FLIGHT, _target([60.0, 0.0, 30.0]), _params(), plan=bad,
                 prev_mode=NavMode.PATH)
    assert s.nav_mode == NavMode.PATH
    # the command goes at the wall (cut to a quarter of the speed by the clutter rule)
    assert s.v_cmd[0] == pytest.approx(SPEED / 4) and abs(s.v_cmd[1]) < 1e-9
    assert not _sent_is_free(p, s.v_cmd)
    assert s.guard_action in (GuardAction.AVOID, GuardAction.BRAKE)
    assert _sent_is_free(p, s.v_setpoint)


def test_back_to_parallel_only_when_the_plan_is_nearly_straight() -> None:
    """Hysteresis: from PATH with the segment free, PATH stays while the plan's rest is
    more than 5 % longer than the straight distance; from PARALLEL it does not."""
    p = np.array([40.0, 0.0, 30.0])
    target = _target([70.0, 0.0, 30.0])
    bent = _plan([[40, 0, 30], [55, 12, 30], [70, 0, 30]])  # 38.4 m for 30 m
    straight = _plan([[40, 0, 30], [55, 0.5, 30], [70, 0, 30]])  # within 5 %
    assert nav_step(0, 0.0, p, FLIGHT, target, _params(), plan=bent,
                    prev_mode=NavMode.PATH).nav_mode == NavMode.PATH
    assert nav_step(0, 0.0, p, FLIGHT, target, _params(), plan=bent,
                    prev_mode=NavMode.PARALLEL).nav_mode == NavMode.PARALLEL
    assert nav_step(0, 0.0, p, FLIGHT, target, _params(), plan=straight,
                    prev_mode=NavMode.PATH).nav_mode == NavMode.PARALLEL


def test_without_a_planner_the_step_is_todays() -> None:
    """``planning`` None (``map.planner.enabled: false``, the daemon): a blocked line of
    sight and a plan given change nothing; the guard alone answers."""
    target = _target([60.0, 0.0, 30.0])
    a = nav_step(0, 0.0, P0, FLIGHT, target, _params(None), plan=_plan(AROUND))
    b = nav_step(0, 0.0, P0, FLIGHT, target, _params(None))
    assert a.nav_mode == b.nav_mode == NavMode.PARALLEL
    assert a.plan is None and a.plan_status is None
    np.testing.assert_array_equal(a.v_setpoint, b.v_setpoint)


def test_path_following_slows_where_its_stop_would_meet_the_wall() -> None:
    """The guard's ray ahead ends at the point the step heads for (the look-ahead
    point, obstacles/avoidance.py ``ahead_s``), so a PATH command toward the plan's
    turn keeps its speed although the wall is just beyond; it is halved where its own
    stop would reach the wall (obstacles/braking.py: 2 m/s^2 stops 12 m/s in 36 m, the
    wall is 17.5 m ahead; 6 m/s in 9 m)."""
    limits = RateLimits(v_min_m_s=0.5, v_max_m_s=SPEED, M1_rad_s=1.0, M2_rad_s=1.0)
    plan = _plan([[10, 0, 30], [24, 0, 30], [24, 30, 30], [60, 30, 30]])
    p = np.array([10.0, 0.0, 30.0])

    def step(brake: BrakeModel):
        # no lag fan: the speed is the command's at once (eq 3), the stop after it
        guard = Guard(WALL, GuardConfig(radius_m=R, detection_range_m=30.0, brake=brake))
        params = NavParams(law=build_law(GuidanceSpec()), limits=limits, speed_m_s=SPEED,
                           Ts=TS, guard=guard, planning=RULE)
        return nav_step(0, 0.0, p, FLIGHT, _target([60.0, 0.0, 30.0]), params, plan=plan)

    s = step(BrakeModel())  # stops at once: the step and the look-ahead point only
    assert s.nav_mode == NavMode.PATH
    np.testing.assert_allclose(s.v_cmd, [SPEED, 0.0, 0.0], atol=1e-9)
    assert s.guard_action == GuardAction.CLEAR
    s = step(BrakeModel(0.0, 2.0, 0.5, TS))
    assert s.nav_mode == NavMode.PATH
    np.testing.assert_allclose(s.v_cmd, [SPEED / 2, 0.0, 0.0], atol=1e-9)
    assert s.guard_action == GuardAction.CLEAR  # the slower command is taken as it is
