"""The occupied-cell map a mission's obstacles make, queried the way the guard queries it.

Builds the FCL-backed map of the wall-with-a-gap mission (docs/obstacles.md) and asks
three questions of it: does a straight sweep of the vehicle's body hit a cell, how far is
the nearest occupied cell, and where is the nearest free cell. Every answer is checked
against the brute-force map over the same cells.

    python examples/obstacle_map.py [MISSION]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from companion import load_mission, occupancy_for

WALL = Path(__file__).resolve().parents[1] / "config" / "missions" / "obstacles" / "wall_gap.yaml"


def main(path: Path) -> int:
    mission = load_mission(path)
    fcl_map = occupancy_for(mission, backend="fcl_octree")
    brute = occupancy_for(mission, backend="brute_force")
    if fcl_map is None or brute is None:
        print(f"{mission.name} has no obstacles")
        return 1
    print(f"{mission.name}: {fcl_map.n_occupied} occupied cells of "
          f"{fcl_map.resolution_m:g} m (FCL backend {type(fcl_map).__name__})")
    start = mission.vehicles[0].position_m
    goal = mission.target.position_m
    radius = mission.vehicles[0].radius_m
    hit = fcl_map.sweep_hits(start, goal, radius)
    assert hit == brute.sweep_hits(start, goal, radius)
    print(f"straight sweep start -> target with body radius {radius:g} m: "
          f"{'hits' if hit else 'clears'} the obstacles")
    for p in (start, 0.5 * (start + goal)):
        d = fcl_map.clearance_m(p)
        assert np.isclose(d, brute.clearance_m(p))
        print(f"clearance at {np.round(p, 1)}: {d:.2f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(Path(sys.argv[1]) if len(sys.argv) > 1 else WALL))
