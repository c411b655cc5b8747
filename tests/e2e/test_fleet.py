"""Synchronous arrival over MAVLink: the fleet harness (one simulated vehicle per
mission vehicle, system ids 1, 3, 4) and one companion each, in one event loop on
loopback. Alone the three would intercept about 16 s apart; each companion hears the
others' positions on its target link and they arrive together."""

from __future__ import annotations

from dataclasses import replace

import pytest
from helpers.paths import ROOT
from test_run_processes import run_validator
from virtual_clock import run_virtual

from companion.cli.run import demo_fleet_engagement, fleet_summary
from companion.mission.loader import load_mission
from companion.sim.offline import simulate

FLEET = ROOT / "config" / "missions" / "fleet" / "three_synchronous.yaml"


@pytest.mark.timeout(900)
def test_three_companions_arrive_together():
    mission = load_mission(FLEET)
    alone = simulate(replace(mission, arrival="independent"), record=False)
    t_alone = [v.time_s for v in alone.vehicles]
    assert max(t_alone) - min(t_alone) > 10.0, t_alone

    # on the lock-step clock (tests/e2e/virtual_clock.py): three companions and the
    # fleet harness in one loop need more CPU than a loaded machine leaves them on
    # real time (every vehicle then ended at max_time)
    reports, fleet = run_virtual(demo_fleet_engagement(mission), 240.0)
    assert [r.outcome for r in reports] == ["intercepted"] * 3, [r.outcome for r in reports]
    at = [r.intercept_loop_s for r in reports]
    assert max(at) - min(at) < 1.0, at  # on one loop clock
    # `parnav demo --json` of a fleet: one run-schema object with every vehicle
    summary = fleet_summary(reports)
    run_validator().validate(summary)
    assert [v["name"] for v in summary["vehicles"]] == ["near", "mid", "far"]
    assert summary["arrival_spread_s"] == pytest.approx(max(at) - min(at), abs=1e-3)
    # every companion planned with its two peers for most of the engagement
    for r in reports:
        assert r.synchronous_steps > 0.8 * r.guidance_steps, (r.synchronous_steps,
                                                                r.guidance_steps)
    # one simulated vehicle per system id; each heard the other two
    assert [v["vehicle"]["setpoints_received"] > 100 for v in fleet["vehicles"]] == [True] * 3
    assert fleet["peer_messages_forwarded"] > 1000
    # the harness's truth: every simulated vehicle ended near the one shared target
    ends = [v["position_enu_m"] for v in fleet["vehicles"]]
    spread = max(abs(a - b) for p in ends for q in ends for a, b in zip(p, q, strict=True))
    assert spread < 15.0, ends
