"""The offline simulator with the global planner (docs/spec/guidance-math.md §14):
wall_gap is intercepted through the gap in path following, with no contact, every
sent step free by brute force; ``enabled: false`` flies the reactive guard alone; the
CSV log and the plot carry the mode and the plan; the re-planner is lazy only where
the step would not read a plan."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers.paths import MISSIONS

from companion.mission.loader import load_mission, parse_mission_text
from companion.navigation.path_mode import NavMode
from companion.navigation.planning import FreeSpaceCache, distance_to_path_m, replanner_for
from companion.navigation.world import occupancy_for
from companion.sim.csv_log import COLUMNS, write_csv_log
from companion.sim.offline import simulate
from companion.sim.plot import plot_results
from estimation.target_estimate import TargetEstimate, predict
from obstacles.brute_force import capsule_hits
from obstacles.occupancy import map_from_decomposition

WALL_GAP = MISSIONS / "obstacles" / "wall_gap.yaml"


def sent_steps_touching(res, occ) -> list[int]:
    """Sent steps whose commanded swept segment (body + margin) touches an occupied
    cell, by brute force over every occupied box of the brute-force map."""
    brute = map_from_decomposition(occ.decomposition, "brute_force")
    boxes = brute.occupied_boxes
    m = res.mission
    r = m.vehicles[0].radius_m + m.map.safety_margin_m
    return [i for i, s in enumerate(res.vehicles[0].steps)
            if s.guard_action != "trapped"
            and capsule_hits(s.p_V, s.p_V + m.sample_time_s * s.v_setpoint, r, boxes)]


@pytest.fixture(scope="module")
def wall_gap():
    mission = load_mission(WALL_GAP)
    occ = occupancy_for(mission)
    cache = FreeSpaceCache()
    return mission, occ, cache, simulate(mission, occupancy=occ, free_spaces=cache)


def test_wall_gap_is_intercepted_through_the_gap_by_path_following(wall_gap) -> None:
    _, occ, _, res = wall_gap
    run = res.vehicles[0]
    assert run.intercepted and run.collisions == 0, run.summary()
    assert run.nav_modes.get("path", 0) > 0 and run.nav_modes.get("parallel", 0) > 0
    assert sum(run.nav_modes.values()) == len(run.steps)
    assert run.plans == len(run.plan_history) > 0
    assert all(p.ok for p in run.plan_history), [p.status for p in run.plan_history]
    assert sent_steps_touching(res, occ) == []
    # the gap is y = 14..34 at x = 60..62: the flown track crosses the wall inside it
    xs = np.array(run.positions_m)
    at_wall = xs[(xs[:, 0] > 59.0) & (xs[:, 0] < 63.0)]
    assert len(at_wall) and np.all((at_wall[:, 1] > 14.0) & (at_wall[:, 1] < 34.0))
    summary = run.summary()
    assert summary["plans"] == run.plans and summary["nav_modes"] == run.nav_modes
    assert "oracle_obstacles_time_s" in summary


def test_the_modes_switch_path_then_parallel(wall_gap) -> None:
    """Blocked at the start (the wall across the line of sight): path following first;
    past the gap, parallel navigation to the end."""
    run = wall_gap[3].vehicles[0]
    modes = [s.nav_mode for s in run.steps]
    first_path = modes.index(NavMode.PATH)
    last_path = len(modes) - 1 - modes[::-1].index(NavMode.PATH)
    assert first_path < 5
    assert all(m == NavMode.PARALLEL for m in modes[last_path + 1:])
    assert run.steps[last_path].p_V[0] > 55.0  # path following until about the wall
    assert NavMode.BRAKE not in modes


def test_disabled_planner_flies_the_reactive_guard_alone(wall_gap) -> None:
    _, occ, cache, _ = wall_gap
    raw = yaml.safe_load(WALL_GAP.read_text())
    raw["map"]["planner"] = {"enabled": False}
    off = parse_mission_text(yaml.safe_dump(raw), "<off>")
    builds = cache.builds
    res = simulate(off, occupancy=occ, free_spaces=cache)
    run = res.vehicles[0]
    assert cache.builds == builds  # no free space is even built
    assert run.plans == 0 and run.nav_modes == {"parallel": len(run.steps)}
    assert all(s.plan is None and s.plan_status is None for s in run.steps)
    assert run.intercepted and run.collisions == 0  # the 20 m gap: the guard finds it
    assert sum(run.guard_actions.get(a, 0) for a in ("avoid", "brake")) > 0


def test_csv_and_plot_record_the_mode_and_the_plan(wall_gap, tmp_path: Path) -> None:
    res = wall_gap[3]
    log = tmp_path / "log.csv"
    rows = write_csv_log(res, log)
    with log.open() as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == rows == len(res.vehicles[0].steps)
    for col in ("nav_mode", "plan_status", "plan_goal_x", "plan_goal_y", "plan_goal_z"):
        assert col in COLUMNS
    modes = [r["nav_mode"] for r in table]
    assert modes.count("path") == res.vehicles[0].nav_modes["path"]
    first = res.vehicles[0].steps[0]
    assert table[0]["plan_status"] == "ok"
    assert float(table[0]["plan_goal_x"]) == pytest.approx(first.plan.goal_m[0], abs=1e-6)
    png = tmp_path / "plan.png"
    plot_results({"parallel": res}, png)
    assert png.stat().st_size > 10_000


def test_the_replanner_is_lazy_only_while_the_plan_is_not_read(wall_gap) -> None:
    """Plans are made while the step is blocked or following, at most every period, and
    not during the parallel-navigation flight past the wall: fewer plans than periods."""
    mission, _, _, res = wall_gap
    run = res.vehicles[0]
    times = [p.t_s for p in run.plan_history]
    for prev, plan in zip(run.plan_history, run.plan_history[1:], strict=False):
        # a period apart, or the vehicle had strayed from the previous plan's path
        start = plan.waypoints_m[0]
        assert (plan.t_s - prev.t_s >= 0.5 - 1e-9
                or distance_to_path_m(prev.waypoints_m, start) > 1.0), (prev.t_s, plan.t_s)
    assert run.plans < run.time_s * mission.map.planner.replan_hz
    last_path = max(s.t_s for s in run.steps if s.nav_mode == NavMode.PATH)
    assert max(times) <= last_path + 0.5 + 1e-9


def test_the_replanners_prediction_is_the_estimates() -> None:
    """The track the re-planner plans against is predict()'s (constant acceleration)
    inside the map's bounds, clamped to them outside."""
    mission = load_mission(WALL_GAP)
    occ = occupancy_for(mission)
    rp = replanner_for(mission, mission.vehicles[0], occ, FreeSpaceCache())
    assert rp is not None
    est = TargetEstimate(0.0, np.array([200.0, 10.0, 30.0]), np.array([5.0, 1.0, 0.0]),
                         np.array([0.1, 0.0, 0.0]), None)
    plan = rp.replan(0.0, mission.vehicles[0].position_m, est)
    assert plan.ok and rp.plans == 1 and rp.plan is plan
    inside = predict(est, 2.0).p_m
    assert np.all(inside < mission.map.bounds_m[1])
    # the goal is where the clamped track is met: on the +x face, beyond which it left
    assert plan.goal_m[0] == pytest.approx(mission.map.bounds_m[1][0] - 1.5 - 0.25, abs=0.3)
    assert not rp.due(0.1, mission.vehicles[0].position_m)
    assert rp.due(0.5, mission.vehicles[0].position_m)
    assert rp.due(0.1, np.array([0.0, -60.0, 30.0]))  # strayed from the path
