"""The companion daemon against the SITL harness over real loopback UDP: intercept,
failsafes and faults. Each engagement runs in this test's event loop."""

from __future__ import annotations

import asyncio
import json

import numpy as np
import pytest
from helpers.paths import ROOT
from helpers.short_engagement import SHORT
from virtual_clock import run_virtual

from companion.cli.run import demo_engagement
from companion.mission.loader import load_mission, parse_mission_text
from sitl_harness.faults import FaultConfig

DEMO = ROOT / "config" / "missions" / "demo.yaml"



def _gcs_set_mode_rtl(address) -> None:
    import socket

    from pymavlink import mavutil
    from pymavlink.dialects.v20 import common as mavlink

    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    _, main, sub = mavutil.px4_map["RTL"]
    msg = gcs.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1 | 128, main, sub,
                                  0, 0, 0, 0)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.sendto(msg.pack(gcs), address)


async def engaged(after_s: float, **kw):
    """Start the short engagement; return (task, harness) ``after_s`` into OFFBOARD."""
    box = {}
    task = asyncio.create_task(demo_engagement(
        short_mission(), on_harness=lambda h: box.setdefault("h", h), **kw))
    while "h" not in box or box["h"].autopilot.mode != "OFFBOARD":
        await asyncio.sleep(0.05)
    await asyncio.sleep(after_s)
    return task, box["h"]


def short_mission():
    return parse_mission_text(SHORT, "short.yaml")


def run(coro, timeout_s=120, backend="pymavlink"):
    """Fly ``coro`` on the lock-step clock (tests/e2e/virtual_clock.py): the harness and
    a pymavlink companion share this loop, so no outcome depends on how much CPU the
    machine leaves them. MAVSDK talks to a ``mavsdk_server`` process: real time."""
    if backend == "pymavlink":
        return run_virtual(coro, timeout_s)
    return asyncio.run(asyncio.wait_for(coro, timeout_s))


@pytest.mark.timeout(600)
@pytest.mark.parametrize("backend,autopilot", [
    ("pymavlink", "px4"), ("pymavlink", "ardupilot"), ("mavsdk", "px4"), ("mavsdk", "ardupilot"),
])
def test_demo_intercepts(backend, autopilot, tmp_path):
    report, harness = run(demo_engagement(load_mission(DEMO), backend=backend,
                                          autopilot=autopilot, log_dir=tmp_path), 150, backend)
    s = report.summary()
    assert report.outcome == "intercepted", s
    v = s["vehicles"][0]
    assert v["intercepted"] and v["time_s"] >= 0.95 * v["oracle_time_s"]
    assert v["time_s"] < 1.5 * v["oracle_time_s"]
    # 50 Hz on the lock-step clock; on the real clock (MAVSDK) the rate is what the
    # machine's load leaves the loop (20-30 Hz seen on a loaded 2-core machine)
    rate_min = 40 if backend == "pymavlink" else 10
    assert s["link"]["rate_hz"] > rate_min and s["link"]["setpoints_sent"] > 1000 * rate_min / 40
    assert harness["mode"] in ("LOITER", "BRAKE")  # left in hold
    # events went out as STATUSTEXT ("engaged", "intercepted")
    assert harness["vehicle"]["received_by_type"].get("STATUSTEXT", 0) >= 2
    # the log is JSON lines, ending with the summary
    lines = (tmp_path / "flight.jsonl").read_text().splitlines()
    assert json.loads(lines[-1])["summary"]["vehicles"][0]["intercepted"] is True
    if backend == "pymavlink":
        from pymavlink import mavutil

        tlog = mavutil.mavlink_connection(str(tmp_path / "flight.tlog"))
        kinds = set()
        for _ in range(5000):
            m = tlog.recv_match()
            if m is None:
                break
            kinds.add(m.get_type())
        assert {"HEARTBEAT", "LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED"} <= kinds


@pytest.mark.timeout(600)
def test_takeoff_from_the_ground_then_intercept():
    report, harness = run(demo_engagement(short_mission(), start="ground", takeoff_alt_m=30.0))
    assert report.outcome == "intercepted", report.summary()
    assert harness["armed"] is True


@pytest.mark.timeout(600)
def test_demo_intercepts_with_loss_and_latency():
    faults = FaultConfig(loss=0.2, latency_ms=100.0, seed=3)
    report, _ = run(demo_engagement(load_mission(DEMO), faults=faults), 150)
    assert report.outcome == "intercepted", report.summary()
    assert report.counters["received"] > 0


@pytest.mark.timeout(600)
def test_target_dropout_holds_then_resumes_and_intercepts():
    seen_modes: list[str] = []
    harness_box = {}

    async def go():
        async def watch():
            while True:
                h = harness_box.get("h")
                if h is not None and (not seen_modes or seen_modes[-1] != h.autopilot.mode):
                    seen_modes.append(h.autopilot.mode)
                await asyncio.sleep(0.05)

        w = asyncio.create_task(watch())
        try:
            return await demo_engagement(
                short_mission(), faults=FaultConfig(target_dropouts=((3.0, 6.0),)),
                on_harness=lambda h: harness_box.setdefault("h", h))
        finally:
            w.cancel()

    report, _ = run(go())
    assert report.outcome == "intercepted", report.summary()
    assert any(f.startswith("target_lost") for f in report.failsafes), report.failsafes
    # offboard -> hold while the target is silent -> offboard again -> hold at the end
    i = seen_modes.index("OFFBOARD")
    j = seen_modes.index("LOITER", i)
    assert "OFFBOARD" in seen_modes[j:], seen_modes


@pytest.mark.timeout(600)
def test_heartbeat_loss_stops_commanding():
    async def go():
        task, h = await engaged(2.0)
        h.close()  # the vehicle goes silent
        return await task

    report, _ = run(go())
    assert report.outcome == "vehicle_link_lost"
    assert "vehicle_link_lost" in report.failsafes
    assert not report.intercepted


@pytest.mark.timeout(600)
def test_pilot_taking_over_is_never_fought():
    async def go():
        task, h = await engaged(2.0)
        # a ground station (system 255) switches the vehicle to RTL over MAVLink
        _gcs_set_mode_rtl(h.vehicle_address)
        while h.autopilot.mode != "RTL":
            await asyncio.sleep(0.02)
        before = h.autopilot.counters["setpoints_received"]
        report = await task
        await asyncio.sleep(1.5)
        return report, before, h.autopilot

    (report, _), before, ap = run(go())
    assert report.outcome == "pilot_override:rtl", report.outcome
    assert ap.mode == "RTL"  # the companion did not switch it back
    assert ap.counters["setpoints_received"] - before <= 3


@pytest.mark.timeout(600)
def test_stop_request_commands_hold():
    async def go():
        stop = asyncio.Event()
        task, h = await engaged(1.0, stop=stop)
        stop.set()
        report, _ = await task
        return report, h.autopilot

    report, ap = run(go())
    assert report.outcome == "stopped_by_signal"
    assert ap.mode == "LOITER"
    assert np.linalg.norm(ap.velocity_enu) < 13.0


@pytest.mark.timeout(600)
def test_target_lost_action_land_over_mavlink():
    """``link.target_lost_action: land``: the target goes silent for good; after the
    timeout the vehicle holds, after the grace the companion commands LAND, says so, and
    the harness's vehicle lands."""
    text = SHORT + "link:\n  target_lost_action: land\n  target_lost_grace: 2.0\n"
    mission = parse_mission_text(text, "<land>")
    box = {}
    report, _ = run(demo_engagement(
        mission, faults=FaultConfig(target_dropouts=((3.0, 1e9),)),
        on_harness=lambda h: box.setdefault("h", h)))
    assert report.outcome == "target_lost_land", report.summary()
    assert any("land" in f for f in report.failsafes), report.failsafes
    assert box["h"].autopilot.mode in ("LAND", "AUTO.LAND") or \
        box["h"].autopilot.landed_state != "in_air", box["h"].autopilot.mode


FENCE = "geofence:\n  bounds: [[-10, -10, 0], [60, 60, 80]]\n  action: {action}\n"


def test_geofence_offline_stops_at_the_fence():
    from companion.sim.offline import simulate

    res = simulate(parse_mission_text(SHORT + FENCE.format(action="hold"), "<fence>"))
    run_ = res.vehicles[0]
    assert run_.ended == "geofence_hold" and not run_.intercepted
    assert run_.summary()["failsafe"] == "geofence_hold"
    p = np.array(run_.positions_m)
    assert np.all(p <= [60.0, 60.0, 80.0]) and np.all(p >= [-10.0, -10.0, 0.0])
    free = simulate(short_mission()).vehicles[0]  # control: without the fence it leaves
    assert free.intercepted and np.max(np.array(free.positions_m)[:, 0]) > 60.0


@pytest.mark.parametrize("action", ["hold", "rtl"])
@pytest.mark.timeout(600)
def test_geofence_over_mavlink_takes_the_fence_action(action):
    mission = parse_mission_text(SHORT + FENCE.format(action=action), "<fence>")
    box = {}
    report, _ = run(demo_engagement(mission, on_harness=lambda h: box.setdefault("h", h)))
    assert report.outcome == f"geofence_{action}", report.summary()
    assert any(f.startswith("geofence") for f in report.failsafes), report.failsafes
    p = np.array(list(report.positions_enu))
    assert np.all(p[:, :2] <= 60.0 + 1.0), p[:, :2].max(axis=0)  # stopped at the fence
    assert box["h"].autopilot.mode == {"hold": "LOITER", "rtl": "RTL"}[action]
