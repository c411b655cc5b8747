"""Obstacles end to end over MAVLink: the companion flies missions with obstacles in
the SITL harness, whose own contact monitor (the truth) must see zero contacts."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers.paths import ROOT
from virtual_clock import run_virtual

from companion.cli.run import demo_engagement
from companion.mission.loader import load_mission
from guidance.limits import FlightState
from sitl_harness.autopilot import AutopilotConfig, SimulatedAutopilot
from sitl_harness.contact import ContactMonitor, occupancy_of
from sitl_harness.models.vehicle import VehicleState

MISSIONS = ROOT / "config" / "missions"


@pytest.mark.timeout(1200)
def test_example4_over_mavlink_zero_contacts(tmp_path):
    """The paper's Example 4 (spheres on the offline path, 70 m/s, ~130-150 s) flown by
    the daemon against the harness: intercept, zero contacts, every step guarded."""
    mission = load_mission(MISSIONS / "paper" / "example4.yaml")
    # at 20 Hz, twice the paper's rate (Ts = 0.1 s): 2,700-3,000 steps, not 7,000 at
    # the default 50 Hz, which made this the suite's longest test (about 100-220 s)
    report, harness = run_virtual(demo_engagement(mission, log_dir=tmp_path, rate_hz=20.0),
                                  360.0)
    s = report.summary()["vehicles"][0]
    assert report.outcome == "intercepted", report.outcome
    assert harness["obstacles"]["contacts"] == 0, harness["obstacles"]
    assert harness["obstacles"]["min_clearance_m"] > 0.0
    assert s["collisions"] == 0 and s["min_clearance_m"] > 0.0, s
    # the guard checked every step against the map (its decisions are logged); whether
    # it must swerve depends on the path, which over MAVLink (20 Hz, the IMM tracker on
    # the paper's dithering target) is not the offline one: the wall test below is the
    # one that cannot be passed without avoiding
    assert sum(report.guard_actions.values()) == report.guidance_steps
    assert 100.0 < report.time_s < 200.0, report.time_s


@pytest.mark.timeout(900)
def test_wall_gap_over_mavlink_zero_contacts(tmp_path):
    """A wall with one gap, with the harness's default airframe (0.3 s lag, 8 m/s^2):
    the daemon's lag-aware guard finds the gap without touching the wall. The guard
    alone (``map.planner.enabled: false``): with the planner the plan leads through the
    gap and the guard need not act (tests/e2e/test_planned_flights.py)."""
    mission = load_mission(MISSIONS / "obstacles" / "wall_gap.yaml")
    assert mission.map is not None
    mission = dataclasses.replace(mission, map=dataclasses.replace(
        mission.map, planner=dataclasses.replace(mission.map.planner, enabled=False)))
    # lock-step clock (tests/e2e/virtual_clock.py): the guard's decisions come at 50 Hz
    # whatever the machine's load (on real time a starved loop touched the wall)
    report, harness = run_virtual(demo_engagement(mission), 200.0)
    assert harness["obstacles"]["contacts"] == 0, harness["obstacles"]
    # judged by the vehicle from its true state: no setpoint led into an occupied cell
    assert harness["obstacles"]["setpoints_into_occupied"] == 0, harness["obstacles"]
    assert harness["obstacles"]["setpoints_checked"] > 100, harness["obstacles"]
    assert report.summary()["vehicles"][0]["collisions"] == 0
    assert report.outcome == "intercepted", report.outcome
    assert report.guard_actions.get("avoid", 0) > 0, report.guard_actions  # it had to act


def test_the_harness_reports_a_contact_as_statustext():
    """The contact monitor is real: a vehicle flown straight through the wall is seen,
    counted once per contact and announced by the autopilot as STATUSTEXT."""
    mission = load_mission(MISSIONS / "obstacles" / "wall_gap.yaml")
    occ = occupancy_of(mission)
    state = VehicleState.initial(np.array([50.0, 0.0, 30.0]), 10.0, 0.0, 0.0)
    ap = SimulatedAutopilot(state, AutopilotConfig(limits=mission.vehicles[0].limits))
    mon = ContactMonitor(occ, 0.5, announce=ap.announce)
    p = np.array([50.0, 0.0, 30.0])
    for _ in range(30):  # 0.5 m steps through x = 60..62
        q = p + np.array([0.5, 0.0, 0.0])
        mon.on_step(0.0, VehicleState(p, np.zeros(3), FlightState(0, 0, 0)),
                    VehicleState(q, np.zeros(3), FlightState(0, 0, 0)))
        p = q
    assert mon.contacts == 1 and mon.contact_steps >= 4
    assert mon.summary()["min_clearance_m"] == 0.0
    texts = [m.text for m in ap.take_outgoing() if m.get_type() == "STATUSTEXT"]
    assert any("Contact with obstacle" in t for t in texts), texts


def test_the_harness_judges_setpoints_from_the_true_state():
    """A velocity setpoint that, held for one period, sweeps the body into the wall is
    counted; the same setpoint far from the wall, or one pointing away, is not."""
    mission = load_mission(MISSIONS / "obstacles" / "wall_gap.yaml")
    mon = ContactMonitor(occupancy_of(mission), 0.5)

    def at(x: float) -> VehicleState:
        return VehicleState(np.array([x, 0.0, 30.0]), np.zeros(3), FlightState(0, 0, 0))

    toward, away = np.array([10.0, 0.0, 0.0]), np.array([-10.0, 0.0, 0.0])
    mon.on_setpoint(0.0, at(40.0), toward, None)   # first: 0.5 s -> 45 m, clear
    # the map's 1 m cells cover the wall from x = 59
    mon.on_setpoint(0.1, at(57.0), toward, None)   # 0.1 s -> 58 m + 0.5 m body: clear
    assert mon.setpoints_into_occupied == 0
    mon.on_setpoint(0.2, at(58.2), toward, None)   # 0.1 s -> 59.2 m: into the wall
    mon.on_setpoint(0.3, at(57.2), away, None)
    assert mon.setpoints_into_occupied == 1
    mon.on_setpoint(0.4, at(50.0), None, np.array([70.0, 0.0, 30.0]))  # path through it
    assert mon.setpoints_into_occupied == 2 and mon.setpoints_checked == 5
