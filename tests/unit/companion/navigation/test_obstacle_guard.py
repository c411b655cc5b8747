"""The collision guard in the navigation step (obstacles/avoidance.py), checked with the
brute-force map (a second, independent implementation of the occupancy queries)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from helpers.paths import ROOT
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from companion.mission.loader import load_mission, parse_mission_text
from companion.navigation.world import occupancy_for
from companion.sim.offline import simulate
from obstacles.brute_force import capsule_hits
from obstacles.occupancy import map_from_decomposition

MISSIONS = ROOT / "config" / "missions"


def _mission(obstacles: list[dict], **over) -> object:
    m = {
        "name": "guard", "sample_time": 0.1, "max_time": over.pop("max_time", 90),
        "capture_radius": 1.0,
        "vehicles": [{"name": "v", "position": [0, 0, 30], "speed": over.pop("speed", 12),
                      "radius": 0.5,
                      "limits": over.pop("limits", {"v_min": 0.5, "v_max": 12,
                                                    "M1": 1.5, "M2": 1.5}),
                      "guidance": {"law": "parallel"}}],
        "target": {"position": over.pop("target", [160, 20, 30]), "speed": 3,
                   "flight_path_angle": "0", "heading": "0.4*sin(0.2*t)"},
        "obstacles": obstacles,
        "map": {"resolution": 1.0, "bounds": [[-40, -80, 0], [240, 120, 80]],
                "safety_margin": 1.0, "detection_range": 30},
    }
    m.update(over)
    return parse_mission_text(yaml.safe_dump(m), "<guard>")


def _sent_steps_touching(res, occ) -> list[int]:
    """Indices of sent steps whose swept *commanded* segment (body + margin) touches an
    occupied cell, by brute force over every occupied box (certified steps only)."""
    boxes = occ.occupied_boxes
    r = res.mission.vehicles[0].radius_m + res.mission.map.safety_margin_m
    Ts = res.mission.sample_time_s
    bad = []
    for i, s in enumerate(res.vehicles[0].steps):
        # an uncertified brake, and the escape from the margin it may have crept into
        # at v_min (the margin, not the body: the callers assert the clearance)
        if s.guard_action in ("trapped", "escape"):
            continue
        if capsule_hits(s.p_V, s.p_V + Ts * s.v_setpoint, r, boxes):
            bad.append(i)
    return bad


def test_a_fast_vehicle_never_passes_a_one_cell_wall():
    """60 m/s at Ts = 0.1 s (6 m a step) at a 1 m thick wall, no way round within the
    detection range: it stops in front of the wall, never beyond it, never touching."""
    wall = [{"box": {"center": [60.5, 20, 40], "size": [1, 400, 80]}}]
    mission = _mission(wall, speed=60, limits={"v_min": 0.5, "v_max": 60},
                       target=[200, 20, 30], max_time=20)
    occ = occupancy_for(mission)
    res = simulate(mission, occupancy=occ)
    run = res.vehicles[0]
    xs = np.array([p[0] for p in run.positions_m])
    assert xs.max() < 60.0 - 1.0, xs.max()  # never at or past the wall (margin kept)
    assert run.collisions == 0 and not run.intercepted
    assert run.guard_actions.get("brake", 0) + run.guard_actions.get("avoid", 0) > 0
    assert _sent_steps_touching(res, occ) == []


def test_without_the_guard_the_same_vehicle_flies_through():
    """Control for the test above: the wall is real (the map without the guard is hit)."""
    wall = [{"box": {"center": [60.5, 20, 40], "size": [1, 400, 80]}}]
    mission = _mission(wall, speed=60, limits={"v_min": 0.5, "v_max": 60},
                       target=[200, 20, 30], max_time=20)
    occ = occupancy_for(mission)
    free = _mission([], speed=60, limits={"v_min": 0.5, "v_max": 60},
                    target=[200, 20, 30], max_time=20)
    res = simulate(free)
    hits = sum(occ.sweep_hits(a, b, 0.5) for a, b in
               zip(res.vehicles[0].positions_m[:-1], res.vehicles[0].positions_m[1:],
                   strict=True))
    assert hits >= 1


spheres = st.lists(
    st.tuples(st.floats(25, 135), st.floats(-30, 50), st.floats(10, 50), st.floats(2, 9)),
    min_size=2, max_size=8)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(spheres)
def test_property_no_sent_step_touches_and_open_fields_are_crossed(field):
    """Random sphere fields between vehicle and target (the start, the target's track
    and the workspace floor kept clear): every step sent is free by brute force, the
    true track never touches, and the target is intercepted."""
    obstacles = []
    for x, y, z, r in field:
        c = np.array([x, y, z])
        if np.linalg.norm(c - [0, 0, 30]) < r + 8 or abs(x - 160) < r + 15:
            continue
        obstacles.append({"sphere": {"center": [x, y, z], "radius": r}})
    if not obstacles:
        obstacles = [{"sphere": {"center": [80, 10, 30], "radius": 6}}]
    mission = _mission(obstacles)
    occ = occupancy_for(mission)
    res = simulate(mission, occupancy=occ)
    run = res.vehicles[0]
    assert _sent_steps_touching(res, occ) == []
    assert run.collisions == 0, run.summary()
    assert run.intercepted, (obstacles, run.summary(), run.guard_actions)


OBSTACLE_MISSIONS = [MISSIONS / "paper" / "example4.yaml",
                     *sorted((MISSIONS / "obstacles").glob("*.yaml"))]


# issue 15's missions, which need the global plan (path following)
PLANNED = ("narrow_gap", "u_trap", "window", "maze_two_floor", "urban_canyon",
           "forest_fast", "wall_gap16")


def test_the_obstacle_missions_are_all_there():
    assert len(OBSTACLE_MISSIONS) >= 12, [p.name for p in OBSTACLE_MISSIONS]
    assert set(PLANNED) <= {p.stem for p in OBSTACLE_MISSIONS}


# one test per mission, so that pytest-xdist spreads them over the workers
@pytest.mark.parametrize("path", OBSTACLE_MISSIONS, ids=lambda p: p.stem)
def test_every_obstacle_mission_is_intercepted_without_contact(path):
    """The shipped obstacle missions (Example 4, wall with a gap, city block, forest,
    the .bt pillars and issue 15's planned ones) in the offline simulator: intercept,
    zero collisions, a clearance of at least the safety margin's worth kept, and the
    sent steps free by brute force (map rebuilt with the brute-force backend)."""
    mission = load_mission(path)
    occ = occupancy_for(mission)
    res = simulate(mission, occupancy=occ)
    run = res.vehicles[0]
    assert run.intercepted and run.collisions == 0, (path.name, run.summary())
    assert run.min_clearance_m > 0.5 * mission.map.safety_margin_m, (path.name,
                                                                      run.min_clearance_m)
    # the obstacles are in the way: the guard avoided, or the plan went round them
    # (map.planner, docs/spec/guidance-math.md §14; with a clean plan the guard may
    # never have to act)
    assert (sum(run.guard_actions.get(a, 0) for a in ("avoid", "brake"))
            + run.nav_modes.get("path", 0)) > 0, path.name
    if path.stem in PLANNED:  # issue 15's: the wall cannot be passed on the line of sight
        assert run.nav_modes.get("path", 0) > 0 and run.plans > 0, run.summary()
    brute = map_from_decomposition(occ.decomposition, "brute_force")
    assert _sent_steps_touching(res, brute) == [], path.name


def test_the_guards_time_budget_brakes_rather_than_search_late():
    """With no time for a search (budget 0), a blocked step is answered by the brake
    ("trapped": uncertified) after one check; without a budget the same step finds a
    way round ("avoid"). The daemon sets the budget below its loop period."""
    from dataclasses import replace

    from companion.navigation.world import guard_for
    from guidance.limits import FlightState

    mission = load_mission(MISSIONS / "obstacles" / "wall_gap.yaml")
    spec = mission.vehicles[0]
    occ = occupancy_for(mission)
    guard = guard_for(mission, spec, occ)
    p = np.array([45.0, 0.0, 30.0])  # 14 m before the wall (x = 59), heading into it
    prev = FlightState.from_velocity(np.array([10.0, 0.0, 0.0]))
    out = guard.step(p, prev.velocity, prev, prev, spec.limits, 0.05, np.array([150.0, 0, 30]))
    assert out.action == "avoid" and out.checked > 1, out
    guard.config = replace(guard.config, time_budget_s=0.0)
    out = guard.step(p, prev.velocity, prev, prev, spec.limits, 0.05, np.array([150.0, 0, 30]))
    assert out.action == "trapped" and out.checked == 1, out
    assert out.flight.v_m_s < prev.v_m_s  # braking


def test_the_daemon_widens_the_guard_by_what_the_link_adds():
    """Stop time = braking + base + round trip + the run of lost setpoints to expect; with no
    reply in time but losses measured, the round trip is taken as RTT_MAX_S. The link's
    share is an input of each step: the guard's configuration is never changed."""
    from companion.daemon.link_delay import LinkDelay
    from companion.link.interface import VehicleStatus
    from companion.mavlink.timesync import RTT_MAX_S
    from companion.navigation.world import guard_for

    mission = load_mission(MISSIONS / "obstacles" / "wall_gap.yaml")
    spec = mission.vehicles[0]
    guard = guard_for(mission, spec, occupancy_for(mission), lagged=True, stop_time=1.0)
    delay = LinkDelay(0.02)

    def status(rtt, loss):
        return VehicleStatus(True, True, "offboard", False, "px4", 0.1,
                             link_rtt_s=rtt, link_loss=loss)

    def stop(st):  # at 10 m/s: the braking, the configured 1 s and the link's share
        return guard.stop_time_s(10.0, delay.extra_stop_s(st))

    base = guard.config.brake.stop_time_s(10.0) + 1.0
    assert guard.config.brake.stop_time_s(10.0) > 0.0  # the vehicle lags: it brakes
    assert stop(status(None, None)) == base  # nothing yet
    assert stop(status(0.4, 0.0)) == pytest.approx(base + 0.4)
    # 0.5**10 < 1e-3
    assert stop(status(0.4, 0.5)) == pytest.approx(base + 0.4 + 10 * 0.02)
    assert stop(status(None, 0.9)) > base + RTT_MAX_S
    assert delay.rtt_max_s == pytest.approx(RTT_MAX_S)
    assert guard.config.stop_time_s == 1.0  # the configuration is the one it was built with


def test_the_link_delay_enters_the_step_as_an_input():
    """The same blocked step, once with no link delay and once with a long one: the
    longer stop time is the step's input (nav_step's ``extra_stop_s``), and the guard
    answers it exactly as a guard configured with that stop time."""
    from companion.navigation.step import nav_params, nav_step
    from companion.navigation.world import guard_for
    from estimation.target_estimate import TargetEstimate
    from guidance.limits import FlightState

    mission = load_mission(MISSIONS / "obstacles" / "wall_gap.yaml")
    spec = mission.vehicles[0]
    occ = occupancy_for(mission)
    p = np.array([40.0, 0.0, 30.0])  # 19 m before the wall (x = 59), heading into it
    flight = FlightState.from_velocity(np.array([10.0, 0.0, 0.0]))
    target = TargetEstimate(0.0, np.array([150.0, 0.0, 30.0]), np.zeros(3), np.zeros(3))

    def step(stop_time, extra):
        guard = guard_for(mission, spec, occ, lagged=True, stop_time=stop_time)
        return nav_step(0, 0.0, p, flight, target, nav_params(spec, 0.05, guard=guard),
                        extra_stop_s=extra)

    for extra in (0.0, 3.0):
        as_input, as_config = step(1.0, extra), step(1.0 + extra, 0.0)
        assert as_input.guard_action == as_config.guard_action
        np.testing.assert_array_equal(as_input.v_setpoint, as_config.v_setpoint)
    assert step(1.0, 3.0).guard_action != "clear"  # 4 s at 10 m/s reaches the wall


def _fenced_wall(fence: bool) -> object:
    """A wall from the ground to the map's top (z = 20) with a gap 45 m off the line of
    sight, a lagged vehicle, the reactive guard alone (no planner); with ``fence`` a
    geofence one metre outside the map (hold)."""
    m = {"name": "fenced", "sample_time": 0.05, "max_time": 20, "capture_radius": 1.0,
         "vehicles": [{"name": "v", "position": [0, 0, 10], "speed": 12, "radius": 0.5,
                       "limits": {"v_min": 0.5, "v_max": 12, "M1": 1.0, "M2": 1.2},
                       "dynamics": {"time_constant": 0.3, "max_accel": 8},
                       "guidance": {"law": "parallel"}}],
         "target": {"position": [90, 0, 10], "speed": 2, "flight_path_angle": "0",
                    "heading": "0"},
         "obstacles": [{"box": {"center": [41, -7.5, 10], "size": [2, 105, 20]}}],
         "map": {"resolution": 1.0, "bounds": [[-20, -60, 0], [140, 60, 20]],
                 "safety_margin": 1.0, "detection_range": 30,
                 "planner": {"enabled": False}}}
    if fence:
        m["geofence"] = {"bounds": [[-21, -61, -1], [141, 61, 21]], "action": "hold"}
    return parse_mission_text(yaml.safe_dump(m), "<fenced>")


def test_the_geofence_is_a_wall_to_the_guard():
    """Without a fence the guard takes the vehicle over the wall, above the map (blank
    there); with one, whose top is a metre above the map's, it keeps the lagging vehicle
    inside: no flown position outside, no fence hold, no contact."""
    open_top = simulate(_fenced_wall(False)).vehicles[0]
    assert max(s.p_V[2] for s in open_top.steps) > 21.0  # the case the fence must stop
    run = simulate(_fenced_wall(True)).vehicles[0]
    top = max(s.p_V[2] for s in run.steps)
    assert run.ended is None and top < 21.0, (run.ended, top)
    assert run.collisions == 0 and len(run.steps) > 100


@pytest.mark.parametrize("down", [True, False], ids=["at the floor", "at the fence"])
def test_a_trapped_brake_turns_away_from_the_floor_and_the_fence(down):
    """The trapped brake is ``v_min`` along the heading (eq 3). Trapped (budget 0: no
    search) while heading down at the floor, or up at the fence's top, it turns away
    within the rate limits (at ``v_min`` eq 3 leaves the angles free) until the step is
    clear, and never crosses;
    held along the heading, the same 60 steps (1.5 m at v_min) would have crossed."""
    from dataclasses import replace

    from companion.navigation.world import guard_for
    from guidance.limits import FlightState

    mission = _fenced_wall(True)  # floor z = 0, fence top z = 21
    spec = mission.vehicles[0]
    guard = guard_for(mission, spec, occupancy_for(mission))
    guard.config = replace(guard.config, time_budget_s=0.0)
    Ts, target = 0.05, np.array([90.0, 0.0, 10.0])
    p = np.array([0.0, 0.0, 1.0 if down else 20.0])
    prev = FlightState.from_velocity(np.array([0.0, 0.0, -0.5 if down else 0.5]))
    zs: list[float] = []
    actions: set[str] = set()
    for _ in range(60):
        out = guard.step(p, prev.velocity, prev, prev, spec.limits, Ts, target)
        actions.add(out.action)
        if out.action == "trapped":
            assert out.flight.v_m_s == pytest.approx(spec.limits.v_min_m_s, rel=1e-3)
        prev = out.flight
        p = p + Ts * prev.velocity
        zs.append(p[2])
    assert (min(zs) > 0.0) if down else (max(zs) < 21.0), (min(zs), max(zs))
    assert "trapped" in actions
    assert (prev.velocity[2] if down else -prev.velocity[2]) > 0.0  # it turned away
