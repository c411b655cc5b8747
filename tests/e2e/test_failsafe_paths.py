"""Fail safe on every path (issue 14): the companion against the SITL harness over
loopback UDP, on the lock-step clock (tests/e2e/virtual_clock.py). Each ending that is
not the pilot's leaves the harness's autopilot in its hold (PX4 AUTO.LOITER, the
harness's "LOITER") or disarmed on the ground, with the JSON summary written.

The faults are real: a flight log on ``/dev/full`` (ENOSPC on every write), a target
path that is not finite within the mission's horizon (the oracle's), a commanded LOS
angle that overflows mid-flight (the step's setpoint is NaN and the link refuses to
send it: ``ValueError`` from ``send_velocity_ned``), a target link nobody sends on, a
forged heartbeat from a second sender, a take-off the vehicle does not complete in
time, a cancelled daemon task. Missions with non-finite expressions are built past the
loader (``dataclasses.replace``): the loader may refuse them, the daemon must survive
them anyway."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import math
import socket
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from helpers.short_engagement import SHORT
from helpers.sitl import free_udp_port
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink
from virtual_clock import run_virtual

from companion.daemon.jsonl_log import SUMMARY_RESERVE_BYTES
from companion.daemon.report import RunConfig, RunReport
from companion.daemon.run import run_companion
from companion.mission.expressions import compile_expression
from companion.mission.loader import parse_mission_text
from companion.mission.model import Mission
from companion.navigation.scenario import initial_state, target_trajectory
from sitl_harness.server import SitlOptions, run_sitl

pytestmark = pytest.mark.e2e

HOLD = "LOITER"  # the harness's PX4 hold mode


def short(extra: str = "") -> Mission:
    return parse_mission_text(SHORT + extra, "short.yaml")


async def fly(mission: Mission, *, start: str = "air", no_target: bool = False,
              during: Callable[[Any, int, asyncio.Task[RunReport]], Any] | None = None,
              box: dict[str, Any] | None = None, stop: asyncio.Event | None = None,
              **cfg: Any) -> tuple[RunReport, Any, list[str]]:
    """Harness + companion (``run_companion`` with ``cfg``) on loopback; the report,
    the harness and the autopilot's modes in order. ``no_target``: the companion
    listens for the target on a port nobody sends to. ``during(harness, vport, task)``
    runs beside the flight (the companion listens for the vehicle on ``vport``);
    ``box["h"]`` is the harness; ``stop`` is the companion's signal event."""
    vport, tport = free_udp_port(), free_udp_port()
    traj = target_trajectory(mission)
    init = initial_state(mission.vehicles[0], traj.p_at(0))
    box = {} if box is None else box
    ready, sitl_stop = asyncio.Event(), asyncio.Event()

    def harness_ready(h: Any) -> None:
        box["h"] = h
        ready.set()

    options = SitlOptions(vehicle_url=f"udpout://127.0.0.1:{vport}",
                          target_url=f"udpout://127.0.0.1:{tport}", start=start,
                          target_start="offboard")
    sitl = asyncio.create_task(run_sitl(mission, traj, init, options=options,
                                        ready=harness_ready, stop=sitl_stop))
    modes: list[str] = []

    async def watch() -> None:
        while True:
            mode = box["h"].autopilot.mode
            if not modes or modes[-1] != mode:
                modes.append(mode)
            await asyncio.sleep(0.02)

    try:
        await asyncio.wait_for(ready.wait(), 10.0)
        listen = free_udp_port() if no_target else tport
        config = RunConfig(mission=mission, vehicle_url=f"udpin://127.0.0.1:{vport}",
                           target_url=f"udpin://127.0.0.1:{listen}",
                           rate_hz=mission.link.setpoint_rate_hz, signing_state_path=None,
                           **cfg)
        watcher = asyncio.create_task(watch())
        task = asyncio.create_task(run_companion(config, stop))
        side = None if during is None else asyncio.create_task(during(box["h"], vport, task))
        try:
            report = await task
        finally:
            watcher.cancel()
            if side is not None:
                await asyncio.wait({side}, timeout=5.0)
                side.cancel()
        await asyncio.sleep(0.5)  # the last mode change reaches the watcher's view
        mode = box["h"].autopilot.mode
        if modes[-1] != mode:
            modes.append(mode)
    finally:
        sitl_stop.set()
        await asyncio.wait({sitl}, timeout=10.0)
        sitl.cancel()
    return report, box["h"], modes


async def engaged(harness: Any, timeout_s: float = 30.0) -> None:
    """Until the harness's autopilot is in OFFBOARD (bounded)."""
    async with asyncio.timeout(timeout_s):
        while harness.autopilot.mode != "OFFBOARD":
            await asyncio.sleep(0.02)


def log_records(log_dir: Path) -> list[dict]:
    data = (log_dir / "flight.jsonl").read_bytes()
    assert data.endswith(b"\n"), data[-200:]
    return [json.loads(line) for line in data.splitlines()]


def events(records: list[dict]) -> list[str]:
    return [r["event"] for r in records if "event" in r]


@pytest.mark.timeout(600)
def test_an_exception_in_the_loop_ends_in_a_commanded_hold_and_the_summary(tmp_path):
    """The commanded LOS pitch overflows 4 s into the flight: the step's setpoint is NaN,
    the link refuses to send it (ValueError). The companion commands the hold, reports
    outcome "error" with the exception, and the log's last line is the summary."""
    m = short()
    v = m.vehicles[0]
    bad = dataclasses.replace(v.guidance, los_pitch=compile_expression(
        "0.3 + 0*exp(1000*(t - 4))"))
    mission = dataclasses.replace(m, vehicles=(dataclasses.replace(v, guidance=bad),))
    report, _, modes = run_virtual(fly(mission, log_dir=tmp_path), 120)
    s = report.summary()
    assert report.outcome == "error", s
    assert s["error"].startswith("ValueError: velocity setpoint must be 3 finite"), s["error"]
    assert "OFFBOARD" in modes and modes[-1] == HOLD, modes
    records = log_records(tmp_path)
    assert records[-1]["summary"]["outcome"] == "error"
    assert records[-1]["summary"]["error"] == s["error"]
    assert any(e.startswith("error: ValueError") for e in events(records))


@pytest.mark.timeout(600)
def test_a_full_log_disk_and_a_non_finite_target_path_do_not_end_the_flight(tmp_path):
    """flight.jsonl is /dev/full (every write fails) and the target's heading overflows
    at 55.7 s, inside max_time but long after the intercept (the oracle sees it at
    engagement, the harness never flies that far): the flight intercepts."""
    (tmp_path / "flight.jsonl").symlink_to("/dev/full")
    m = short()
    heading = compile_expression("0.5 + 0.3*sin(0.4*t) + 0*exp(1000*(t - 55))")
    mission = dataclasses.replace(m, target=dataclasses.replace(m.target, heading=heading))
    report, h, modes = run_virtual(fly(mission, log_dir=tmp_path), 120)
    s = report.summary()
    assert report.outcome == "intercepted", s
    assert s["vehicles"][0]["oracle_time_s"] is None
    assert report.counters["log_errors"] >= 1 and report.counters["log_dropped"] > 100
    assert report.counters["log_bytes"] == 0
    assert modes[-1] == HOLD, modes
    # connected, engaged, log degraded, oracle time unknown, intercepted: STATUSTEXTs
    assert h.summary()["vehicle"]["received_by_type"].get("STATUSTEXT", 0) >= 5


@pytest.mark.timeout(600)
def test_no_target_data_ends_in_hold_with_its_statustext(tmp_path):
    mission = short("link:\n  target_lost_grace: 3.0\n")  # no-target timeout 1 + 3 s
    report, h, modes = run_virtual(fly(mission, no_target=True, log_dir=tmp_path), 120)
    assert report.outcome == "no_target", report.summary()
    assert any(f.startswith("no_target") for f in report.failsafes), report.failsafes
    assert "OFFBOARD" not in modes and modes[-1] == HOLD, modes
    evs = events(log_records(tmp_path))
    assert any(e.startswith("waiting for target data") for e in evs), evs
    assert any(e.startswith("no_target: no target data in 4 s") for e in evs), evs
    assert h.summary()["vehicle"]["received_by_type"].get("STATUSTEXT", 0) >= 3


def _spoof_hold(vport: int) -> None:
    """One HEARTBEAT from a second sender claiming to be system 1 in PX4 AUTO.LOITER."""
    _, main, sub = mavutil.px4_map["LOITER"]
    spoofer = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = spoofer.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                   mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                                   | mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                                   (main << 16) | (sub << 24), mavlink.MAV_STATE_ACTIVE)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.sendto(msg.pack(spoofer), ("127.0.0.1", vport))


@pytest.mark.timeout(600)
def test_one_spoofed_heartbeat_does_not_end_the_engagement(tmp_path):
    async def spoof(h: Any, vport: int, _task: Any) -> None:
        await engaged(h)
        await asyncio.sleep(2.0)
        # the companion sees the forged mode until the vehicle's next own heartbeat
        # (1 Hz), at most 1 s: less than the 1.2 s confirmation
        _spoof_hold(vport)

    report, _, modes = run_virtual(fly(short(), during=spoof, log_dir=tmp_path), 120)
    assert report.outcome == "intercepted", report.summary()
    assert not any(f.startswith("pilot_override") for f in report.failsafes)
    evs = events(log_records(tmp_path))
    # a session that confirms modes itself (a second heartbeat) never shows the forged
    # one; one that passes it on leaves it to the supervisor, which must resume
    if "mode hold seen: confirming" in evs:
        assert any("not a pilot override, resuming" in e for e in evs), evs
    i = modes.index("OFFBOARD")
    assert modes[i:] == ["OFFBOARD", HOLD], modes  # OFFBOARD until the end's hold


@pytest.mark.timeout(600)
def test_a_take_off_that_fails_after_arming_disarms_on_the_ground():
    """The vehicle does not complete the take-off in time (no time at all): the
    companion armed it, it is still on the ground, so it is disarmed."""
    report, h, _ = run_virtual(fly(short(), start="ground", takeoff_alt_m=30.0,
                                   takeoff_timeout_s=0.0), 120)
    assert report.outcome == "takeoff_failed", report.summary()
    assert report.error is not None and "take-off failed: LinkTimeout" in report.error
    assert h.autopilot.counters.get("setpoints_received", 0) == 0
    assert h.autopilot.armed is False and h.autopilot.landed_state == "on_ground"


@pytest.mark.timeout(600)
def test_a_bad_take_off_altitude_arms_nothing():
    report, h, _ = run_virtual(fly(short(), start="ground", takeoff_alt_m=math.nan), 60)
    assert report.outcome == "takeoff_failed", report.summary()
    assert "take-off altitude" in (report.error or "")
    assert h.autopilot.armed is False


@pytest.mark.timeout(600)
def test_a_cancelled_daemon_commands_the_hold_first():
    """Ctrl-C under ``asyncio.run`` cancels the main task: the hold goes out before
    the cancellation propagates."""
    async def cancel(h: Any, _vport: int, task: asyncio.Task[RunReport]) -> None:
        await engaged(h)
        await asyncio.sleep(1.0)
        task.cancel()

    box: dict[str, Any] = {}

    async def go() -> bool:
        try:
            await fly(short(), during=cancel, box=box)
        except asyncio.CancelledError:
            return True
        return False

    assert run_virtual(go(), 120) is True
    assert box["h"].autopilot.mode == HOLD, box["h"].autopilot.mode


@pytest.mark.timeout(600)
def test_a_signal_during_the_take_off_disarms_or_holds():
    """SIGINT while the companion takes off: the take-off is abandoned at once, and
    the vehicle it armed is disarmed if still on the ground, else left in hold."""
    async def signal_once_armed(h: Any, _vport: int, _task: Any) -> None:
        async with asyncio.timeout(30.0):
            while not h.autopilot.armed:
                await asyncio.sleep(0.01)
        stop.set()

    stop = asyncio.Event()

    async def go() -> tuple[RunReport, Any, list[str]]:
        return await fly(short(), start="ground", takeoff_alt_m=30.0,
                         during=signal_once_armed, stop=stop)

    report, h, _ = run_virtual(go(), 120)
    assert report.outcome == "stopped_by_signal", report.summary()
    assert "take-off failed" in (report.error or "")
    ap = h.autopilot
    assert (not ap.armed and ap.landed_state == "on_ground") or ap.mode == HOLD, \
        (ap.armed, ap.landed_state, ap.mode)


@pytest.mark.timeout(600)
def test_a_log_at_its_size_bound_keeps_flying_and_ends_with_the_summary(tmp_path):
    bound = SUMMARY_RESERVE_BYTES + 20_000  # room for about 40 step records
    report, _, modes = run_virtual(fly(short(), log_dir=tmp_path, log_max_bytes=bound), 120)
    assert report.outcome == "intercepted", report.summary()
    assert report.counters["log_dropped"] > 100 and report.counters["log_errors"] == 0
    records = log_records(tmp_path)
    assert (tmp_path / "flight.jsonl").stat().st_size <= bound
    assert records[-1]["summary"]["outcome"] == "intercepted"
    assert records[-1]["summary"]["log"]["dropped"] == report.counters["log_dropped"]
    assert modes[-1] == HOLD, modes
