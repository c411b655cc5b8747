"""Hostile peers against a real engagement (issue 14): the companion flies the SITL
harness over loopback UDP while a third party attacks its links.

* an unsigned impostor of system 1 sends ``time_boot_ms = 0`` positions 1 km away: the
  companion's view of the vehicle does not move, the packets are counted;
* one spoofed HOLD heartbeat does not end the engagement;
* on a signed link, a relay holds authentic target packets back 8 s: by their signing
  timestamps they are stale, the target is lost (no "target_regained", no intercept);
* 60 kB unauthenticated datagrams on a signed link do not grow the tlog.

The flights run on the lock-step clock (tests/e2e/virtual_clock.py) except the relay's:
the sender's signing clock is the wall clock, so that one flies on the real clock.
"""

from __future__ import annotations

import asyncio
import json
import socket
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from helpers.short_engagement import SHORT
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from virtual_clock import run_virtual

from companion.daemon.run import RunConfig, RunReport, run_companion
from companion.link.pymavlink_backend import PymavlinkVehicleLink
from companion.mission.loader import parse_mission_text
from companion.mission.model import Mission
from companion.navigation.scenario import initial_state, target_trajectory
from sitl_harness.server import SitlHarness, SitlOptions, run_sitl

pytestmark = pytest.mark.timeout(600)  # wall time: a loaded machine flies slowly
KEY_HEX = "3c" * 16 + "a5" * 16
PX4_HOLD = 50593792  # AUTO.LOITER (docs/spec/mavlink-notes.md "Modes")
CUSTOM = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
Attack = Callable[[tuple[str, int], SitlHarness], Awaitable[None]]


def mission(signed: bool = False) -> Mission:
    text = SHORT + (f'link:\n  signing_key: "{KEY_HEX}"\n' if signed else "")
    return parse_mission_text(text, "hostile.yaml")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def until(pred: Callable[[], bool], timeout_s: float) -> None:
    async with asyncio.timeout(timeout_s):
        while not pred():
            await asyncio.sleep(0.05)


async def fly(m: Mission, tmp: Path, attack: Attack, *, target_port: int | None = None,
              companion_tport: int | None = None, stop: asyncio.Event | None = None,
              ) -> tuple[RunReport, dict[str, Any]]:
    """Harness + companion on free loopback ports (as ``demo_engagement``), and
    ``attack(companion's vehicle address, harness)`` once the harness is in OFFBOARD.
    ``target_port``: where the harness sends the target (a relay), else straight to
    the companion, which listens on ``companion_tport`` (default: a free port)."""
    vport, tport = free_port(), companion_tport or free_port()
    box: dict[str, SitlHarness] = {}
    ready, sitl_stop = asyncio.Event(), asyncio.Event()

    def harness_ready(h: SitlHarness) -> None:
        box["h"] = h
        ready.set()

    traj = target_trajectory(m)
    options = SitlOptions(vehicle_url=f"udpout://127.0.0.1:{vport}",
                          target_url=f"udpout://127.0.0.1:{target_port or tport}")
    sitl = asyncio.create_task(run_sitl(m, traj, initial_state(m.vehicles[0], traj.p_at(0)),
                                        options=options, ready=harness_ready, stop=sitl_stop))

    async def attacker() -> None:
        await until(lambda: box["h"].autopilot.mode == "OFFBOARD", 60.0)
        await attack(("127.0.0.1", vport), box["h"])

    attack_task: asyncio.Task[None] | None = None
    try:
        await asyncio.wait_for(ready.wait(), 10.0)
        cfg = RunConfig(mission=m, vehicle_url=f"udpin://127.0.0.1:{vport}",
                        target_url=f"udpin://127.0.0.1:{tport}", log_dir=tmp / "log",
                        signing_state_path=tmp / "signing_ts")
        attack_task = asyncio.create_task(attacker())
        report = await run_companion(cfg, stop)
    finally:
        if attack_task is not None:
            attack_task.cancel()
            await asyncio.gather(attack_task, return_exceptions=True)
        sitl_stop.set()
        summary = await asyncio.wait_for(sitl, 10.0)
    return report, summary


def events(tmp: Path) -> list[str]:
    lines = (tmp / "log" / "flight.jsonl").read_text().splitlines()
    return [r["event"] for r in map(json.loads, lines) if "event" in r]


def impostor() -> mavlink2.MAVLink:
    return mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)  # claims the vehicle's id


def test_an_unsigned_impostor_with_zero_stamps_does_not_move_the_vehicle(tmp_path):
    sent = []

    async def attack(addr: tuple[str, int], h: SitlHarness) -> None:
        mav = impostor()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for _ in range(36):  # 18 a second for 2 s, 1.2 km from the engagement
                msg = mavlink2.MAVLink_local_position_ned_message(0, 1200.0, 0.0, -30.0,
                                                                   0.0, 0.0, 0.0)
                s.sendto(bytes(msg.pack(mav)), addr)
                sent.append(msg)
                await asyncio.sleep(1 / 18)

    report, _ = run_virtual(fly(mission(), tmp_path, attack), 150)
    assert len(sent) == 36
    s = report.summary()
    positions = np.array(list(report.positions_enu))
    # the engagement is inside 200 m of the origin: no 1.2 km jump was ever used
    assert len(positions) > 50 and np.max(np.linalg.norm(positions, axis=1)) < 300.0
    assert s["link"]["rejected"]["invalid_values"] >= 36  # counted, every one
    assert report.outcome == "intercepted", s


def test_one_spoofed_hold_heartbeat_does_not_end_the_engagement(tmp_path):
    async def attack(addr: tuple[str, int], h: SitlHarness) -> None:
        await asyncio.sleep(3.0)  # well into the engagement
        hb = mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, CUSTOM | ARMED,
            PX4_HOLD, mavlink2.MAV_STATE_ACTIVE, 3)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(bytes(hb.pack(impostor())), addr)

    report, _ = run_virtual(fly(mission(), tmp_path, attack), 150)
    assert report.outcome == "intercepted", report.summary()
    assert not any(e.startswith("pilot_override") for e in events(tmp_path))


class DelayingRelay(asyncio.DatagramProtocol):
    """harness -> relay -> companion for the target link: passes datagrams through until
    :meth:`hold_back` and from then on delivers each one ``delay_s`` late (authentic
    signed packets, untouched). The companion's replies go back at once."""

    def __init__(self, companion: tuple[str, int], delay_s: float) -> None:
        self.companion, self.delay_s = companion, delay_s
        self.harness: Any = None
        self.transport: asyncio.DatagramTransport | None = None
        self.holding = False
        self.delivered_late = 0

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: Any) -> None:
        assert self.transport is not None
        if tuple(addr[:2]) == self.companion:  # our heartbeat to the target source
            if self.harness is not None:
                self.transport.sendto(data, self.harness)
            return
        self.harness = addr
        if not self.holding:
            self.transport.sendto(data, self.companion)
            return
        asyncio.get_running_loop().call_later(self.delay_s, self._late, data)

    def _late(self, data: bytes) -> None:
        if self.transport is not None and not self.transport.is_closing():
            self.transport.sendto(data, self.companion)
            self.delivered_late += 1


@pytest.mark.realtime  # the sender's signing clock is the wall clock
def test_a_relay_holding_signed_target_packets_back_makes_the_target_stale(tmp_path):
    async def main() -> tuple[RunReport, DelayingRelay]:
        loop = asyncio.get_running_loop()
        relay_port, tport = free_port(), free_port()
        stop = asyncio.Event()
        relay = DelayingRelay(("127.0.0.1", tport), 8.0)
        transport, _ = await loop.create_datagram_endpoint(
            lambda: relay, local_addr=("127.0.0.1", relay_port))

        async def attack(addr: tuple[str, int], h: SitlHarness) -> None:
            await asyncio.sleep(1.0)
            relay.holding = True
            # the held-back packets arrive 8 s later; give them 4 s to (not) revive it
            await until(lambda: relay.delivered_late > 0, 30.0)
            await asyncio.sleep(4.0)
            stop.set()

        try:
            report, _ = await asyncio.wait_for(
                fly(mission(signed=True), tmp_path, attack, target_port=relay_port,
                    companion_tport=tport, stop=stop), 120)
        finally:
            transport.close()
        return report, relay

    report, relay = asyncio.run(main())
    log = events(tmp_path)
    assert relay.delivered_late > 50  # the companion did get the authentic late packets
    assert report.outcome != "intercepted", report.summary()
    assert any("target_lost" in f for f in report.failsafes), report.failsafes
    assert not any(e.startswith("target_regained") for e in log), log


def test_unauthenticated_60_kb_datagrams_do_not_grow_the_tlog(tmp_path):
    flood_bytes = []

    async def attack(addr: tuple[str, int], h: SitlHarness) -> None:
        mav = impostor()
        hb = bytes(mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, CUSTOM, 0,
            mavlink2.MAV_STATE_ACTIVE, 3).pack(mav))
        datagram = (hb * (60_000 // len(hb))).ljust(60_000, b"\0")  # unsigned, 60 kB
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for _ in range(100):
                s.sendto(datagram, addr)
                flood_bytes.append(len(datagram))
                await asyncio.sleep(0.02)

    report, _ = run_virtual(fly(mission(signed=True), tmp_path, attack), 150)
    flood = sum(flood_bytes)
    tlog = (tmp_path / "log" / "flight.tlog").stat().st_size
    assert flood == 6_000_000
    assert report.outcome == "intercepted", report.summary()
    assert tlog < 1_500_000, tlog  # the flight's own signed traffic only
    s = report.summary()["link"]
    assert s["rejected"]["malformed"] + s["rejected"]["unsigned"] >= 50


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full (ENOSPC)")
def test_a_full_log_disk_is_counted_and_the_link_flies_on(tmp_path):
    """The tlog on /dev/full (every write fails with ENOSPC, no root needed): counted in
    ``tlog_errors``, logging stops (said once by STATUSTEXT), the link connects and
    streams as usual."""

    async def main() -> tuple[dict[str, object], int, str | None, dict[str, Any]]:
        link = PymavlinkVehicleLink("udpin://127.0.0.1:0", tlog_path="/dev/full")
        await link.open()
        port = link.local_address[1]
        m = mission()
        traj = target_trajectory(m)
        stop = asyncio.Event()
        box: dict[str, SitlHarness] = {}
        sitl = asyncio.create_task(run_sitl(
            m, traj, initial_state(m.vehicles[0], traj.p_at(0)),
            options=SitlOptions(vehicle_url=f"udpout://127.0.0.1:{port}",
                                target_url=f"udpout://127.0.0.1:{free_port()}"),
            ready=lambda h: box.setdefault("h", h), stop=stop))
        try:
            await link.connect(15.0)
            for _ in range(250):  # 5 s of 50 Hz setpoints: far more than a write buffer
                link.send_velocity_ned([0.0, 0.0, 0.0])
                await asyncio.sleep(0.02)
            telemetry = await link.wait_telemetry(2.0)
            assert telemetry is not None and link.status.connected
            received = int(box["h"].autopilot.counters["setpoints_received"])
            tlog = link._shell.tlog  # the writer itself: why it stopped
            counters, stopped = link.counters(), None if tlog is None else tlog.stopped
        finally:
            await link.close()
            stop.set()
            summary = await asyncio.wait_for(sitl, 10.0)
        return counters, received, stopped, summary

    counters, received, stopped, summary = run_virtual(main(), 120)
    assert counters["tlog_errors"] == 1 and int(counters["tlog_dropped"]) > 0, counters
    assert stopped is not None and "write error" in stopped
    assert received >= 200  # the flight went on
    assert summary["vehicle"]["received_by_type"].get("STATUSTEXT", 0) == 1
