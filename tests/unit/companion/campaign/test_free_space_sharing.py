"""A campaign worker builds a point's free space once for all its seeds (issue 15):
the planner's free space is the costliest part of a run with obstacles."""

from __future__ import annotations

from helpers.paths import ROOT

from companion.campaign import outcome
from companion.mission.loader import load_mission
from companion.navigation.world import occupancy_for


def test_the_seeds_of_one_point_share_the_free_space() -> None:
    mission = load_mission(ROOT / "config" / "missions" / "obstacles" / "wall_gap16.yaml")
    occ = occupancy_for(mission)
    before = outcome._FREE_SPACES.builds
    runs = [outcome.fly(mission, seed, occ) for seed in range(2)]
    assert outcome._FREE_SPACES.builds == before + 1
    assert all(r[0].intercepted and r[0].collisions == 0 for r in runs)
    # another point (another map object) gets its own
    outcome.fly(mission, 0, occupancy_for(mission))
    assert outcome._FREE_SPACES.builds == before + 2
