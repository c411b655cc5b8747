"""Both vehicle-link backends against the SITL harness, over loopback UDP, in one loop.

``sitl_harness.server.run_sitl`` runs in the same event loop as the link under test,
on free ports (the harness binds ``udpin://127.0.0.1:0`` and reports its address
through ``ready``; one test turns it around). Each flight test takes off from the
ground, streams velocity setpoints, starts offboard (PX4 OFFBOARD / ArduPilot GUIDED),
checks that the telemetry moves as commanded, and holds. Nothing is mocked.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import AsyncIterator, Callable, Coroutine
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pytest
from helpers.paths import ROOT
from pymavlink import mavutil
from virtual_clock import run_virtual

from companion.link.factory import create_target_source, create_vehicle_link
from companion.link.interface import (
    LinkError,
    LinkTimeout,
    UdpUrl,
    VehicleLink,
    parse_udp_url,
    takeoff_tolerance_m,
)
from companion.link.mavsdk_backend import MavsdkVehicleLink
from companion.link.pymavlink_backend import PymavlinkTargetSource, PymavlinkVehicleLink
from companion.mission.loader import load_mission
from companion.mission.model import Mission
from companion.navigation.scenario import initial_state, target_trajectory
from sitl_harness.faults import FaultConfig
from sitl_harness.server import SitlHarness, run_sitl

DEMO = ROOT / "config" / "missions" / "demo.yaml"
ALT_M = 5.0
V_CMD_NED = np.array([3.0, -1.5, 0.0])
STREAM_PERIOD_S = 0.05
T = TypeVar("T")


@pytest.fixture(scope="module")
def demo() -> Mission:
    return load_mission(DEMO)


@contextlib.asynccontextmanager
async def sitl(mission: Mission, **kwargs: Any) -> AsyncIterator[SitlHarness]:
    """run_sitl on free loopback ports (unless URLs are given), stopped on exit."""
    kwargs.setdefault("vehicle_url", "udpin://127.0.0.1:0")
    kwargs.setdefault("target_url", "udpin://127.0.0.1:0")
    trajectory = target_trajectory(mission)
    state0 = initial_state(mission.vehicles[0], trajectory.p_at(0))
    loop = asyncio.get_running_loop()
    opened: asyncio.Future[SitlHarness] = loop.create_future()
    stop = asyncio.Event()

    def ready(h: SitlHarness) -> None:
        if not opened.done():
            opened.set_result(h)

    task = asyncio.create_task(run_sitl(mission, trajectory, state0, ready=ready, stop=stop,
                                        **kwargs))
    try:
        async with asyncio.timeout(10):
            await asyncio.wait({opened, task}, return_when=asyncio.FIRST_COMPLETED)
        if task.done():
            task.result()  # raises what went wrong
        yield opened.result()
    finally:
        stop.set()
        with contextlib.suppress(asyncio.CancelledError):
            await asyncio.wait_for(task, 10)


def url_of(h: SitlHarness, which: str = "vehicle") -> str:
    _host, port = h.vehicle_address if which == "vehicle" else h.target_address
    return f"udpout://127.0.0.1:{port}"


def fly(main: Callable[[], Coroutine[Any, Any, T]], backend: str = "pymavlink") -> T:
    """Run ``main()``: with pymavlink on the lock-step clock (tests/e2e/virtual_clock.py;
    harness and link share the loop, so the flight's timing does not depend on the
    machine's load); MAVSDK talks to a ``mavsdk_server`` process, so on real time."""
    if backend == "pymavlink":
        return run_virtual(main())
    return asyncio.run(main())


def make_link(backend: str, url: str, **kwargs: Any) -> VehicleLink:
    if backend == "pymavlink":
        return PymavlinkVehicleLink(url, **kwargs)
    return MavsdkVehicleLink(url, **kwargs)


@contextlib.asynccontextmanager
async def streaming(link: VehicleLink, v_ned: np.ndarray) -> AsyncIterator[list[float]]:
    """Send ``v_ned`` every 50 ms in the background; yields the send times."""
    sent: list[float] = []

    async def run() -> None:
        while True:
            sent.append(link.send_velocity_ned(v_ned))
            await asyncio.sleep(STREAM_PERIOD_S)

    task = asyncio.create_task(run())
    try:
        yield sent
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


async def fly_offboard_leg(link: VehicleLink, hold_raw: set[str]) -> None:
    """Stream, start offboard, check the motion, hold (the shared part of every flight)."""
    async with streaming(link, V_CMD_NED) as sent:
        await asyncio.sleep(1.2)  # PX4 wants the stream for about 1 s first (notes)
        await link.start_offboard(5.0)
        assert link.status.mode == "offboard"
        await asyncio.sleep(1.5)  # the harness' velocity response settles (tau 0.3 s)
        a = await link.wait_telemetry(2.0)
        await asyncio.sleep(2.0)
        b = await link.wait_telemetry(2.0)
        # about 95 setpoints by now at 20 Hz; a starved real-time loop (MAVSDK) sends
        # fewer in the same time: stream on until 62 went out (the harness must count
        # more than 60), bounded
        async with asyncio.timeout(30.0):
            while len(sent) < 62:
                await asyncio.sleep(STREAM_PERIOD_S)
        assert len(sent) >= 60
        intervals = np.diff(sent)
        # the pacing is asyncio.sleep's: on real time a loaded machine stretches it
        assert np.all(intervals > 0) and np.median(intervals) == pytest.approx(
            STREAM_PERIOD_S, rel=1.0)
    np.testing.assert_allclose(b.v_ned_m_s, V_CMD_NED, atol=0.3)
    moved = (b.p_ned_m - a.p_ned_m) / (b.arrival_s - a.arrival_s)
    np.testing.assert_allclose(moved, V_CMD_NED, atol=0.3)
    await link.hold(5.0)
    st = link.status
    assert st.mode == "hold" and st.mode_raw in hold_raw and st.armed and st.connected
    await asyncio.sleep(2.0)
    slow = await link.wait_telemetry(2.0)
    assert np.linalg.norm(slow.v_ned_m_s) < 0.5  # the vehicle stopped in hold


async def take_off_from_ground(link: VehicleLink, autopilot: str) -> None:
    await link.connect(15.0)
    st = link.status
    assert (st.connected, st.autopilot, st.armed) == (True, autopilot, False)
    assert st.since_heartbeat_s is not None and st.since_heartbeat_s < 1.5
    ground = await link.wait_telemetry(3.0)
    assert ground.p_ned_m[2] == pytest.approx(0.0, abs=0.1)
    await asyncio.sleep(0.5)  # landed state streams at 5 Hz (MAVSDK asks for 1 Hz)
    assert link.status.landed is True
    await link.arm(10.0)
    assert link.status.armed
    await link.takeoff(ALT_M, 30.0)
    up = link.latest_telemetry()
    assert up is not None and -up.p_ned_m[2] >= ALT_M - takeoff_tolerance_m(ALT_M)
    assert link.status.landed is False


FLIGHTS = [
    ("pymavlink", "px4", {"LOITER"}),
    ("pymavlink", "ardupilot", {"LOITER"}),
    ("mavsdk", "px4", {"HOLD"}),  # MAVSDK's FlightMode names
    ("mavsdk", "ardupilot", {"HOLD"}),  # BRAKE, reported by MAVSDK as HOLD
]


@pytest.mark.timeout(600)
@pytest.mark.parametrize(("backend", "autopilot", "hold_raw"), FLIGHTS,
                         ids=[f"{b}-{a}" for b, a, _ in FLIGHTS])
def test_ground_takeoff_offboard_and_hold(demo, backend, autopilot, hold_raw):
    async def main() -> dict[str, Any]:
        async with sitl(demo, autopilot=autopilot, start="ground") as h:
            link = make_link(backend, url_of(h))
            try:
                await take_off_from_ground(link, autopilot)
                await fly_offboard_leg(link, hold_raw)
                counters = link.counters()
            finally:
                await link.close()
            return {"counters": counters, "harness": h.autopilot.counters,
                    "mode": h.autopilot.mode}

    out = fly(main, backend)
    c = out["counters"]
    assert c["received"] > 300  # about 200 messages per second from the harness
    assert c["rejected"] == dict.fromkeys(c["rejected"], 0) and len(c["rejected"]) == 6
    assert out["harness"]["setpoints_received"] > 60
    assert out["mode"] == ("LOITER" if backend == "pymavlink" or autopilot == "px4"
                           else "BRAKE")


@pytest.mark.timeout(600)
@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_start_offboard_without_setpoints_is_refused_at_once(demo, backend):
    async def main() -> None:
        async with sitl(demo, autopilot="px4", start="air") as h:
            link = make_link(backend, url_of(h))
            try:
                await link.connect(15.0)
                st = link.status
                assert (st.mode, st.armed, st.landed) == ("hold", True, False)
                loop = asyncio.get_running_loop()  # the loop's clock, virtual or real
                t0 = loop.time()
                with pytest.raises(LinkError) as err:
                    await link.start_offboard(5.0)
                assert err.value.result == "NO_SETPOINT_SET"
                assert err.value.origin == "start_offboard()"
                assert loop.time() - t0 < 1.0
                assert link.status.mode == "hold"
            finally:
                await link.close()

    fly(main, backend)


@pytest.mark.timeout(600)
def test_pymavlink_px4_denies_offboard_without_a_long_enough_stream(demo):
    """PX4 (the harness) wants ~1 s of stream: a single setpoint is TEMPORARILY_REJECTED."""
    async def main() -> None:
        async with sitl(demo, autopilot="px4", start="air") as h:
            link = PymavlinkVehicleLink(url_of(h))
            try:
                await link.connect(15.0)
                link.send_velocity_ned([1.0, 0.0, 0.0])
                with pytest.raises(LinkError) as err:
                    await link.start_offboard(5.0)
                assert err.value.result == "TEMPORARILY_REJECTED"
            finally:
                await link.close()

    fly(main)


@pytest.mark.timeout(600)
def test_pymavlink_udpin_from_air_with_tlog(demo, tmp_path):
    """The harness sends to us (its default direction); everything lands in a tlog."""
    tlog = tmp_path / "flight.tlog"

    async def main() -> dict[str, Any]:
        link = PymavlinkVehicleLink("udpin://127.0.0.1:0", tlog_path=tlog)
        await link.open()
        port = link.local_address[1]
        try:
            async with sitl(demo, autopilot="px4", start="air",
                            vehicle_url=f"udpout://127.0.0.1:{port}") as h:
                await link.connect(15.0)
                st = link.status
                assert (st.mode, st.mode_raw, st.armed, st.autopilot) == (
                    "hold", "LOITER", True, "px4")
                start = await link.wait_telemetry(2.0)
                np.testing.assert_allclose(start.p_ned_m, [0.0, 0.0, -30.0], atol=0.05)
                link.statustext("parnav: e2e", 6)
                await fly_offboard_leg(link, {"LOITER"})
                rx = dict(h.autopilot.counters)
        finally:
            await link.close()
        return rx

    fly(main)
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    seen: dict[tuple[int, str], int] = {}
    stamps = []
    for _ in range(100_000):
        m = log.recv_match()
        if m is None:
            break
        key = (m.get_srcSystem(), m.get_type())
        seen[key] = seen.get(key, 0) + 1
        stamps.append(m._timestamp)
    assert seen[(245, "HEARTBEAT")] >= 5 and seen[(1, "HEARTBEAT")] >= 5
    assert seen[(245, "SET_POSITION_TARGET_LOCAL_NED")] >= 60
    assert seen[(245, "COMMAND_LONG")] >= 2 and seen[(1, "COMMAND_ACK")] >= 2
    assert seen[(245, "STATUSTEXT")] == 1
    assert seen[(1, "LOCAL_POSITION_NED")] > 200
    # epoch stamps (not time since boot): they follow the loop's clock from the wall
    # time at open, and the lock-step clock runs behind the wall on a loaded machine by
    # at most the test's duration
    assert np.all(np.diff(stamps) >= 0) and abs(stamps[-1] - time.time()) < 60 + 600


@pytest.mark.timeout(600)
def test_corrupted_datagrams_are_counted_and_the_link_survives(demo):
    async def main() -> dict[str, Any]:
        faults = FaultConfig(corrupt=0.2, seed=3)
        async with sitl(demo, autopilot="px4", start="air", faults=faults) as h:
            link = PymavlinkVehicleLink(url_of(h))
            try:
                await link.connect(15.0)
                samples = [await link.wait_telemetry(2.0) for _ in range(100)]
                assert all(np.all(np.isfinite(s.p_ned_m)) for s in samples)
                return link.counters()
            finally:
                await link.close()

    c = fly(main)
    malformed, received = c["rejected"]["malformed"], c["received"]
    assert malformed > 20
    assert 0.1 < malformed / (malformed + received) < 0.3  # ~20 % of the datagrams


AIR = [(b, a) for b in ("pymavlink", "mavsdk") for a in ("px4", "ardupilot")]


@pytest.mark.timeout(600)
@pytest.mark.parametrize(("backend", "autopilot"), AIR, ids=[f"{b}-{a}" for b, a in AIR])
def test_rtl_then_land_from_the_air(demo, backend, autopilot):
    async def main() -> str:
        async with sitl(demo, autopilot=autopilot, start="air") as h:
            link = make_link(backend, url_of(h))
            try:
                await link.connect(15.0)
                assert link.status.landed is False
                await link.rtl(5.0)
                assert link.status.mode == "rtl" and h.autopilot.mode == "RTL"
                await link.land(5.0)
                assert link.status.mode == "land"
                before = link.latest_telemetry()
                await asyncio.sleep(1.5)
                after = await link.wait_telemetry(2.0)
                assert after.p_ned_m[2] > before.p_ned_m[2] + 0.5  # descending (NED down)
                return h.autopilot.mode
            finally:
                await link.close()

    assert fly(main, backend) == "LAND"


@pytest.mark.timeout(600)
@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_a_refused_command_raises_with_the_vehicle_result(demo, backend):
    """ArduPilot refuses NAV_TAKEOFF in the air: the error carries its result."""
    async def main() -> None:
        async with sitl(demo, autopilot="ardupilot", start="air") as h:
            link = make_link(backend, url_of(h))
            try:
                await link.connect(15.0)
                with pytest.raises(LinkError) as err:
                    await link.takeoff(5.0, 10.0)
                assert err.value.origin == "takeoff()"
                assert err.value.result == ("DENIED" if backend == "pymavlink"
                                            else "COMMAND_DENIED")
                assert not isinstance(err.value, LinkTimeout)
            finally:
                await link.close()

    fly(main, backend)


def _rate_mission(tmp_path: Path, rate_hz: float) -> Mission:
    text = DEMO.read_text() + f"  measurement:\n    rate_hz: {rate_hz}\n"
    path = tmp_path / "rate.yaml"
    path.write_text(text)
    return load_mission(path)


@pytest.mark.timeout(600)
def test_target_measurements_arrive_at_the_mission_rate(tmp_path):
    mission = _rate_mission(tmp_path, 10.0)
    assert mission.target.measurement.rate_hz == 10.0

    async def main() -> tuple[list, dict]:
        async with sitl(mission, autopilot="px4", start="air", target_start="now") as h:
            source = PymavlinkTargetSource(url_of(h, "target"), mission.link)
            await source.start()
            try:
                first = await source.wait_target(5.0)  # our heartbeat made it reply
                got = [first]
                stream = source.measurements()
                t_end = asyncio.get_running_loop().time() + 3.0
                while asyncio.get_running_loop().time() < t_end:
                    async with asyncio.timeout(1.0):
                        got.append(await anext(stream))
                await stream.aclose()
                return got, source.counters()
            finally:
                await source.close()

    got, counters = fly(main)
    arrivals = np.array([m.arrival_s for m in got])
    rate = (len(arrivals) - 1) / (arrivals[-1] - arrivals[0])
    assert rate == pytest.approx(10.0, rel=0.15)
    assert all(m.source_msg == "FOLLOW_TARGET" for m in got)
    speeds = [np.linalg.norm(m.v_enu_m_s) for m in got]
    np.testing.assert_allclose(speeds, mission.target.speed_m_s, atol=0.05)
    # positions follow the reported velocity (ENU on both: frames and geodesy agree)
    a, b = got[1], got[-1]
    dt = (b.timestamp_ms - a.timestamp_ms) / 1e3
    mean_v = (b.p_enu_m - a.p_enu_m) / dt
    assert np.linalg.norm(mean_v - 0.5 * (a.v_enu_m_s + b.v_enu_m_s)) < 0.5
    assert counters["rejected"]["gated"] == 0 and counters["rejected"]["malformed"] == 0


@pytest.mark.timeout(600)
@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_target_waits_at_its_initial_position_until_offboard(demo, backend):
    """With target_start=offboard the target sits at the mission's p_G(0), in ENU."""
    async def main() -> tuple[list, Any]:
        async with sitl(demo, autopilot="ardupilot", start="air") as h:
            link = make_link(backend, url_of(h))
            source = PymavlinkTargetSource(url_of(h, "target"), demo.link)
            await source.start()
            try:
                await link.connect(15.0)
                got = [await source.wait_target(5.0) for _ in range(10)]
                return got, link.status
            finally:
                await source.close()
                await link.close()

    got, status = fly(main, backend)
    assert status.autopilot == "ardupilot" and status.mode == "hold"
    for m in got:
        np.testing.assert_allclose(m.p_enu_m, demo.target.position_m, atol=0.05)
        np.testing.assert_allclose(m.v_enu_m_s, 0.0, atol=1e-6)
    rate = (len(got) - 1) / (got[-1].arrival_s - got[0].arrival_s)
    # every step: 20 Hz; on real time (MAVSDK) a loaded machine's late harness ticks send
    # only the newest sample, so the rate there is a scheduling matter: widened
    rel = 0.2 if backend == "pymavlink" else 0.5
    assert rate == pytest.approx(1.0 / demo.sample_time_s, rel=rel)


@pytest.mark.timeout(600)
@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_connect_times_out_without_a_vehicle(backend):
    async def main() -> None:
        import socket

        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        link = make_link(backend, f"udpout://127.0.0.1:{port}")
        loop = asyncio.get_running_loop()  # the loop's clock, virtual or real
        t0 = loop.time()
        try:
            with pytest.raises(LinkError) as err:
                await link.connect(1.5)
            assert err.value.result == "TIMEOUT" and err.value.origin == "connect()"
            assert 1.0 < loop.time() - t0 < 5.0
        finally:
            await link.close()

    fly(main, backend)


def test_bad_urls_and_options_are_refused():
    link = PymavlinkVehicleLink("udpout://127.0.0.1:9")
    with pytest.raises(ValueError, match="ardupilot_hold_mode"):
        PymavlinkVehicleLink("udpout://127.0.0.1:9", ardupilot_hold_mode="LAND")
    with pytest.raises(ValueError, match="udpin"):
        PymavlinkVehicleLink("tcp://127.0.0.1:9")
    with pytest.raises(ValueError, match="udpin"):
        MavsdkVehicleLink("serial:///dev/ttyUSB0")
    assert link.status.connected is False and link.latest_telemetry() is None
    assert link.counters()["received"] == 0  # safe to read in a finally, even unopened


def test_udp_urls():
    assert parse_udp_url("udpin://0.0.0.0:14540") == UdpUrl("udpin", "0.0.0.0", 14540)
    assert parse_udp_url("udpin://:14550") == UdpUrl("udpin", "0.0.0.0", 14550)
    assert parse_udp_url("udpout://localhost:14560") == UdpUrl("udpout", "127.0.0.1", 14560)
    assert str(parse_udp_url("udpin://127.0.0.1:0")) == "udpin://127.0.0.1:0"
    for bad in ("udp://:14540", "udpout://127.0.0.1:0", "udpout://:14540",
                "udpin://127.0.0.1:70000", "udpin://127.0.0.1"):
        with pytest.raises(ValueError):
            parse_udp_url(bad)


def test_link_errors_carry_result_and_origin():
    import pickle

    e = LinkError("DENIED", "arm()", "MAV_CMD 400")
    assert (e.result, e.origin, e.detail) == ("DENIED", "arm()", "MAV_CMD 400")
    assert str(e) == "arm() failed with DENIED: MAV_CMD 400"
    t = LinkTimeout("takeoff()", "altitude")
    assert isinstance(t, LinkError) and isinstance(t, TimeoutError) and t.result == "TIMEOUT"
    for err in (e, t):
        back = pickle.loads(pickle.dumps(err))
        assert (type(back), back.result, back.origin, back.detail) == (
            type(err), err.result, err.origin, err.detail)


def test_factories_follow_the_mission_link_block(demo):
    from dataclasses import replace

    link = replace(demo.link, vehicle_url="udpin://127.0.0.1:0", backend="mavsdk")
    assert isinstance(create_vehicle_link(link), MavsdkVehicleLink)
    assert isinstance(create_vehicle_link(link, backend="pymavlink"), PymavlinkVehicleLink)
    with pytest.raises(ValueError, match="backend"):
        create_vehicle_link(link, backend="dronekit")
    source = create_target_source(link)
    assert isinstance(source, PymavlinkTargetSource)
