"""A run that keeps no record (campaigns) skips the LOS covariance guidance never
reads: the engagement itself must be the same, bit for bit."""

from __future__ import annotations

from helpers.paths import ROOT

from companion.mission.loader import load_mission
from companion.sim.offline import simulate


def test_no_record_flies_the_same_engagement():
    mission = load_mission(ROOT / "config" / "missions" / "noisy" / "demo_noisy.yaml")
    full = simulate(mission, record=True)
    bare = simulate(mission, record=False)
    assert full.vehicles[0].steps and full.vehicles[0].steps[-1].C_LOS is not None
    assert not bare.vehicles[0].steps
    assert bare.summary() == full.summary()
