"""Issue 15's planning missions offline, beyond what every obstacle mission shows
(tests/unit/companion/navigation/test_obstacle_guard.py flies them all: intercept, no
contact by brute force, path following used): the controls without the planner, the
plan's effect on the narrow gap, the obstacle-aware oracle."""

from __future__ import annotations

import yaml
from helpers.paths import MISSIONS

from companion.mission.loader import load_mission, parse_mission_text
from companion.sim.offline import simulate


def _without_planner(name: str):
    raw = yaml.safe_load((MISSIONS / "obstacles" / f"{name}.yaml").read_text())
    raw["map"]["planner"] = {"enabled": False}
    return parse_mission_text(yaml.safe_dump(raw), f"<{name} without planner>")


def test_the_u_trap_holds_the_guard_alone_and_not_the_planner() -> None:
    """Control: the same U-trap with ``map.planner.enabled: false`` is never left (the
    reactive guard brakes in the dead end until max_time), so the intercept above is
    the planner's."""
    run = simulate(_without_planner("u_trap")).vehicles[0]
    assert not run.intercepted and run.collisions == 0, run.summary()
    assert run.plans == 0 and set(run.nav_modes) == {"parallel"}


def test_the_narrow_gap_is_found_sooner_with_the_plan() -> None:
    """The gap off the line of sight: the guard alone searches along the wall (and
    leaves the map's fence, or finds the gap late); path following flies to it at once
    (within the issue's worst bound, 1.30, of the straight-line oracle t* <= t*_obs)."""
    planned = simulate(load_mission(MISSIONS / "obstacles" / "narrow_gap.yaml")).vehicles[0]
    alone = simulate(_without_planner("narrow_gap")).vehicles[0]
    assert planned.intercepted and planned.time_s is not None
    assert planned.oracle_time_s is not None
    assert planned.time_s <= 1.30 * planned.oracle_time_s, planned.summary()
    assert not alone.intercepted or (alone.time_s is not None
                                     and planned.time_s < 0.75 * alone.time_s), (
        planned.summary(), alone.summary())


def test_the_obstacle_oracle_is_reported_when_asked() -> None:
    """``oracle_obstacles=True``: t*_obs from the geodesic field (obstacles.geodesic) is in
    the run and its summary; the wall across the line of sight makes it later than the
    straight-line t*, and no flight beats it (up to the marching error, 0.1 s here)."""
    mission = load_mission(MISSIONS / "obstacles" / "narrow_gap.yaml")
    run = simulate(mission, oracle_obstacles=True).vehicles[0]
    t_obs, t_star = run.oracle_obstacles_time_s, run.oracle_time_s
    assert t_obs is not None and t_star is not None and run.time_s is not None
    assert t_obs > t_star
    assert run.time_s >= t_obs - 0.1
    assert run.summary()["oracle_obstacles_time_s"] == round(t_obs, 6)
    assert simulate(mission, record=False).vehicles[0].oracle_obstacles_time_s is None
