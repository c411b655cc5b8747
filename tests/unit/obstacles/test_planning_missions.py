"""The global planner (obstacles/free_space.py, obstacles/planner.py) on the obstacle
missions of issue 15 and on seeded random worlds (sitl_harness/worlds.py): from the
vehicle's start to the target's start the plan is OK, and every segment of it is free
of the occupied cells by brute force (the exact capsule test of obstacles/brute_force.py,
radius R = body + margin) and inside the workspace. The straight segment is blocked in
each (tests/unit/sitl_harness/test_worlds.py), so an OK plan is a detour the reactive
guard alone does not find in wall_gap16 and u_trap (docs/obstacles.md "Weak spots")."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from helpers.paths import MISSIONS

from companion.mission.loader import load_mission, mission_from_raw
from companion.mission.model import Mission
from companion.navigation.scenario import target_path
from obstacles.brute_force import capsule_hits
from obstacles.decomposition import decompose
from obstacles.free_space import FreeSpace
from obstacles.occupancy import map_from_decomposition
from obstacles.planner import PathPlanner, PlanStatus
from sitl_harness.worlds import world_family

NEW = ("narrow_gap", "u_trap", "window", "maze_two_floor", "urban_canyon", "forest_fast",
       "wall_gap16")
# 12 worlds of the family, three of each kind (the kinds come in turn)
RANDOM = [world_family(100)[i] for i in (0, 1, 2, 3, 36, 41, 46, 51, 88, 93, 98, 99)]


def _check_plan(name: str, mission: Mission, blocked: bool) -> None:
    """``blocked``: the straight start -> target segment must be blocked (then the plan
    is a detour, three waypoints at least)."""
    spec = mission.map
    assert spec is not None
    v = mission.vehicles[0]
    R = v.radius_m + spec.safety_margin_m
    decomp = decompose(mission.obstacles, spec.resolution_m, bounds_m=spec.bounds_m)
    occ = map_from_decomposition(decomp, "auto")
    start, goal = v.position_m, target_path(mission)[2][0]
    straight_blocked = occ.sweep_hits(start, goal, R)
    assert straight_blocked or not blocked, name
    free = FreeSpace.build(decomp, R, spec.planner.min_cell_for(spec.resolution_m))
    plan = PathPlanner(free, occ, R).plan(start, goal)
    assert plan.status == PlanStatus.OK, (name, plan.status)
    w = plan.waypoints_m
    assert len(w) >= 2 and (len(w) >= 3 or not straight_blocked), name
    assert np.linalg.norm(w[0] - start) <= 2 * R and np.linalg.norm(w[-1] - goal) <= 2 * R
    assert plan.length_m == pytest.approx(float(np.sum(np.linalg.norm(np.diff(w, axis=0),
                                                                      axis=1))))
    assert plan.length_m >= float(np.linalg.norm(goal - start)) - 4 * R
    boxes = decomp.occupied_boxes_m
    b = decomp.bounds_m
    for p0, p1 in itertools.pairwise(w):
        assert not capsule_hits(p0, p1, R, boxes), (name, p0, p1)
    assert np.all(w >= b[0]) and np.all(w <= b[1]), name


@pytest.mark.parametrize("name", NEW)
def test_every_new_mission_is_planned_through_free_space(name: str) -> None:
    _check_plan(name, load_mission(MISSIONS / "obstacles" / f"{name}.yaml"), blocked=True)


@pytest.mark.parametrize("name,raw", RANDOM, ids=[n for n, _ in RANDOM])
def test_random_worlds_are_planned_through_free_space(name: str, raw: dict) -> None:
    _check_plan(name, mission_from_raw(raw, {}, name, None),
                blocked=name.startswith(("wall_gap", "u_trap")))
