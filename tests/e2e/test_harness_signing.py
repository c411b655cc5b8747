"""The harness's side of MAVLink 2 signing: its check refuses unsigned, wrongly signed
and replayed packets, counts each by kind and never acts on one; a forged packet does
not block the genuine stream (pymavlink's own check would); its outgoing timestamps
survive a restart, a clock stepped back and a crash. Real UDP on 127.0.0.1."""

from __future__ import annotations

import asyncio
import itertools
import socket
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mission.loader import parse_mission_text
from companion.navigation.scenario import initial_state, target_trajectory
from sitl_harness.server import SitlOptions, run_sitl
from sitl_harness.signing_clock import RESERVE_S, UNITS_PER_S, SigningClock, signing_now

KEY = bytes.fromhex("11" * 16 + "e4" * 16)
WRONG = bytes(range(32))
MISSION = """\
name: harness_signed
sample_time: 0.1
max_time: 30
vehicles:
  - name: v
    position: [0, 0, 30]
    speed: 10
    limits: {v_min: 0.5, v_max: 20, M1: 1.0, M2: 1.0}
target:
  position: [200, 0, 30]
  speed: 5
  heading: 3.14159
link:
  signing_key: "KEY"
""".replace("KEY", KEY.hex())


def _packer(key: bytes | None) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 1
        mav.signing.timestamp = signing_now(time.time())
    return mav


def _arm(mav: mavlink2.MAVLink) -> bytes:
    return bytes(mavlink2.MAVLink_command_long_message(
        1, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav))


def _land(mav: mavlink2.MAVLink) -> bytes:
    return bytes(mavlink2.MAVLink_command_long_message(
        1, 1, mavlink2.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav))


def test_harness_refuses_and_counts_by_kind(tmp_path):
    """50 unsigned, 50 wrongly signed (with timestamps a day ahead, on the stream the
    genuine sender then uses) and 50 replays of one good packet, the forged ones asking
    the airborne vehicle to land: none is acted on (it stays armed, not in LAND), each
    is counted under its kind; the one good original is accepted."""
    mission = parse_mission_text(MISSION, "harness_signed.yaml")
    traj = target_trajectory(mission)
    state = initial_state(mission.vehicles[0], traj.p_at(0))
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.setblocking(False)
    port = peer.getsockname()[1]
    seen: dict = {}

    async def main():
        stop = asyncio.Event()
        opts = SitlOptions(vehicle_url=f"udpout://127.0.0.1:{port}",
                           target_url="udpout://127.0.0.1:9",
                           signing_state=str(tmp_path / "ts"))
        ready = asyncio.Event()

        def on_ready(h):
            seen["h"] = h
            ready.set()

        task = asyncio.create_task(run_sitl(mission, traj, state, options=opts,
                                            ready=on_ready, stop=stop))
        await asyncio.wait_for(ready.wait(), 10)
        loop = asyncio.get_running_loop()
        data, addr = await asyncio.wait_for(loop.sock_recvfrom(peer, 4096), 10)
        assert data[0] == mavlink2.PROTOCOL_MARKER_V2 and data[2] & 1  # it signs
        h = seen["h"]
        unsigned, wrong, good = _packer(None), _packer(WRONG), _packer(KEY)
        wrong.signing.timestamp += 86_400 * UNITS_PER_S
        packets = [_land(unsigned) for _ in range(50)] + [_land(wrong) for _ in range(50)]
        packets += [_arm(good)] * 51  # arming an armed vehicle: harmless when accepted
        for i, p in enumerate(packets):
            peer.sendto(p, addr)
            if i % 10 == 9:
                await asyncio.sleep(0.01)
        async with asyncio.timeout(10):
            while h.summary()["links"]["vehicle"]["auth_rejected"] < 150:
                await asyncio.sleep(0.02)
        await asyncio.sleep(0.2)
        mode, armed = h.autopilot.mode, h.autopilot.armed
        stop.set()
        summary = await asyncio.wait_for(task, 10)
        return summary, mode, armed

    try:
        summary, mode, armed = asyncio.run(main())
    finally:
        peer.close()
    v = summary["links"]["vehicle"]
    assert v["signed"] and v["auth_rejected"] == 150, v
    assert v["auth_rejected_by"] == {"unsigned": 50, "bad_signature": 50, "replayed": 50}, v
    assert armed and "LAND" not in mode.upper(), mode
    assert summary["vehicle"]["commands_received"] == 1, summary["vehicle"]  # the original
    assert (tmp_path / "ts").read_text().strip().isdigit()  # the timestamps persisted


def test_signing_clock_is_strictly_increasing_and_survives_restarts(tmp_path):
    path = tmp_path / "state" / "ts"
    now = [1_800_000_000.0]
    clock = SigningClock(path, wall_clock=lambda: now[0])
    ts = [clock.next() for _ in range(1000)]  # faster than the 10 us clock ticks
    assert all(b > a for a, b in itertools.pairwise(ts))
    clock.close()
    assert int(path.read_text()) == ts[-1]
    now[0] -= 3600.0  # the wall clock stepped back an hour
    again = SigningClock(path, wall_clock=lambda: now[0])
    assert again.next() > ts[-1]
    # a crash (no close): the reserve written while running covers what was sent
    sent = [again.next() for _ in range(10)]
    assert int(path.read_text()) >= sent[-1]
    assert int(path.read_text()) >= ts[-1] + int(RESERVE_S * UNITS_PER_S)
    third = SigningClock(path, wall_clock=lambda: now[0])
    assert third.next() > sent[-1]
    # no state file: the wall clock alone
    assert SigningClock(None, wall_clock=lambda: now[0]).next() == signing_now(now[0])
