"""The asyncio shell and UDP endpoints over real loopback sockets, in-process."""

from __future__ import annotations

import asyncio
import json
import signal
import socket
import subprocess

import pytest
from helpers.sitl import PARNAV, stop_process
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_process import start_sitl
from virtual_clock import run_virtual

from companion.mission.loader import load_mission
from companion.navigation.scenario import initial_state, target_trajectory
from sitl_harness.faults import FaultConfig
from sitl_harness.server import SitlHarness, SitlOptions, run_sitl
from sitl_harness.udp import EndpointError, UdpLink, parse_url

# a loaded machine takes tens of seconds to start a `parnav` process (imports)
pytestmark = pytest.mark.timeout(300)
CLI_TIMEOUT_S = 150.0


@pytest.mark.parametrize(("url", "expect"), [
    ("udpin://0.0.0.0:14540", ("udpin", "0.0.0.0", 14540)),
    ("udpin://:14540", ("udpin", "0.0.0.0", 14540)),
    ("udpin://localhost:0", ("udpin", "127.0.0.1", 0)),
    ("udpout://127.0.0.1:14560", ("udpout", "127.0.0.1", 14560)),
])
def test_urls_accepted(url, expect):
    ep = parse_url(url)
    assert (ep.mode, ep.host, ep.port) == expect


@pytest.mark.parametrize("url", ["udp://:14540", "udpout://0.0.0.0:14540", "udpout://10.1.2.3:5",
                                 "udpin://192.168.1.2:14540", "udpout://127.0.0.1:0",
                                 "udpin://127.0.0.1:99999", "tcp://127.0.0.1:5760", "14540"])
def test_urls_refused(url):
    with pytest.raises(EndpointError):
        parse_url(url)


class Client:
    """A bare pymavlink client on a UdpLink: packs as 245/190, parses every datagram."""

    def __init__(self, link: UdpLink) -> None:
        self.link = link
        self.mav = mavlink.MAVLink(None, 245, 190)
        self.parser = mavlink.MAVLink(None, 0, 0)
        self.parser.robust_parsing = True

    def send(self, msg) -> None:
        self.link.send(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256

    async def expect(self, predicate, timeout_s: float):
        loop = asyncio.get_running_loop()  # the loop's clock, virtual or real
        deadline = loop.time() + timeout_s
        while (left := deadline - loop.time()) > 0:
            got = await self.link.recv(left)
            if got is None:
                break
            for m in self.parser.parse_buffer(got[0]) or []:
                if predicate(m):
                    return m
        return None


def _harness(mission_file, **kw) -> SitlHarness:
    mission = load_mission(mission_file)
    traj = target_trajectory(mission)
    opts = SitlOptions(vehicle_url="udpin://127.0.0.1:0", target_url="udpin://127.0.0.1:0", **kw)
    return SitlHarness(mission, traj, initial_state(mission.vehicles[0], traj.p_at(0)), opts)


def test_udp_links_udpin_replies_to_the_last_sender():
    async def main():
        server = await UdpLink.open("udpin://127.0.0.1:0", queue_size=2)
        assert not server.send(b"nobody yet")
        host, port = server.local_address
        client = await UdpLink.open(f"udpout://{host}:{port}")
        for i in range(4):
            assert client.send(b"%d" % i)
        await asyncio.sleep(0.2)
        assert server.counters.received == 4 and server.counters.queue_dropped == 2
        assert (await server.recv(1.0))[0] == b"0"
        assert server.send(b"reply")
        assert (await client.recv(1.0))[0] == b"reply"
        assert await client.recv(0.05) is None
        server.close()
        client.close()
    asyncio.run(main())


def test_harness_over_udp_offboard_engages_the_target(mission_file):
    async def main():
        h = _harness(mission_file)
        await h.open()
        stop = asyncio.Event()
        task = asyncio.create_task(h.run(stop))
        v = Client(await UdpLink.open(f"udpout://127.0.0.1:{h.vehicle_address[1]}"))
        t = Client(await UdpLink.open(f"udpout://127.0.0.1:{h.target_address[1]}"))
        try:
            v.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
            t.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
            hb = await v.expect(lambda m: m.get_type() == "HEARTBEAT", 3.0)
            assert hb is not None and hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
            assert hb.custom_mode == 50593792 and hb.base_mode & 128  # air start: hold, armed
            ft = await t.expect(lambda m: m.get_type() == "FOLLOW_TARGET", 3.0)
            assert ft is not None and ft.get_srcSystem() == 2 and list(ft.vel) == [0, 0, 0]
            for _ in range(30):  # 1.5 s of setpoints at 20 Hz, then OFFBOARD
                v.send(mavlink.MAVLink_set_position_target_local_ned_message(
                    0, 1, 1, 1, 3527, 0, 0, 0, 0.0, 2.0, 0.0, 0, 0, 0, 0, 0))
                await asyncio.sleep(0.05)
            v.send(mavlink.MAVLink_command_long_message(1, 1, 176, 0, 129, 6, 0, 0, 0, 0, 0))
            ack = await v.expect(lambda m: m.get_type() == "COMMAND_ACK", 2.0)
            assert ack is not None and ack.result == 0 and ack.target_system == 245
            moving = await t.expect(lambda m: m.get_type() == "FOLLOW_TARGET"
                                    and max(map(abs, m.vel)) > 1.0, 3.0)
            assert moving is not None  # the target flies once OFFBOARD was entered
            assert h.publisher.engaged_at_s == h.autopilot.engaged_at_s is not None
        finally:
            stop.set()
            await asyncio.wait_for(task, 5.0)
            v.link.close()
            t.link.close()
        s = h.summary()
        json.dumps(s)
        assert s["vehicle"]["commands_acked"] == 1 and s["vehicle"]["setpoints_received"] == 30
        assert s["links"]["vehicle"]["socket"]["received"] == 32
    run_virtual(main())  # lock-step clock (tests/e2e/virtual_clock.py): no late stream


def test_faults_apply_in_both_directions(mission_file):
    async def main():
        lossy = _harness(mission_file, faults=FaultConfig(loss=1.0))
        await lossy.open()
        task = asyncio.create_task(lossy.run())
        c = Client(await UdpLink.open(f"udpout://127.0.0.1:{lossy.vehicle_address[1]}"))
        for _ in range(5):
            c.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        assert await c.expect(lambda m: True, 1.0) is None  # nothing comes back ...
        assert lossy.autopilot.counters["received"] == 0  # ... and nothing got in
        assert lossy.summary()["links"]["vehicle"]["socket"]["received"] == 5
        task.cancel()  # cancellation closes the sockets
        with pytest.raises(asyncio.CancelledError):
            await task
        assert lossy._vehicle.udp._transport.is_closing()
        c.link.close()

        slow = _harness(mission_file, faults=FaultConfig(latency_ms=150))
        await slow.open()
        stop = asyncio.Event()
        task = asyncio.create_task(slow.run(stop))
        c = Client(await UdpLink.open(f"udpout://127.0.0.1:{slow.vehicle_address[1]}"))
        c.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        await asyncio.sleep(0.5)  # the harness learns the client address 150 ms later
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        c.send(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        ack = await c.expect(lambda m: m.get_type() == "COMMAND_ACK", 2.0)
        rtt = loop.time() - t0
        assert ack is not None and 0.29 <= rtt <= 0.6  # 150 ms each way
        stop.set()
        await asyncio.wait_for(task, 5.0)
        c.link.close()
    run_virtual(main())  # lock-step clock: the round trip is the injected latency


def test_run_sitl_signals_ready_and_stops(mission_file):
    mission = load_mission(mission_file)
    traj = target_trajectory(mission)
    seen = []

    async def main():
        stop = asyncio.Event()

        def ready(h):
            seen.append(h.vehicle_address)
            asyncio.get_running_loop().call_later(0.3, stop.set)

        return await asyncio.wait_for(run_sitl(
            mission, traj, initial_state(mission.vehicles[0], traj.p_at(0)),
            autopilot="ardupilot", vehicle_url="udpin://127.0.0.1:0",
            target_url="udpin://127.0.0.1:0", start="ground", ready=ready, stop=stop), 5.0)

    summary = run_virtual(main())  # lock-step clock: 0.3 s are 60 ticks at 200 Hz
    assert seen and seen[0][1] > 0
    assert summary["autopilot"] == "ardupilot" and summary["armed"] is False
    assert summary["landed_state"] == "on_ground" and summary["ticks"] >= 40


def test_dynamics_defaults_and_mission_overrides(mission_file, tmp_path):
    h = _harness(mission_file)
    assert (h.autopilot.config.time_constant_s, h.autopilot.config.max_accel_m_s2) == (0.3, 8.0)
    text = mission_file.read_text().replace(
        "    limits:", "    dynamics:\n      time_constant: 0.5\n      max_accel: 4\n    limits:")
    other = tmp_path / "dyn.yaml"
    other.write_text(text)
    h = _harness(other)
    assert (h.autopilot.config.time_constant_s, h.autopilot.config.max_accel_m_s2) == (0.5, 4.0)
    h = _harness(other, time_constant_s=0.1, max_accel_m_s2=float("inf"))
    assert (h.autopilot.config.time_constant_s, h.autopilot.config.max_accel_m_s2) == (0.1, None)


# ------------------------------------------------------------------ the CLI
def test_cli_prints_ready_and_exits_0_on_sigterm(mission_file):
    proc = start_sitl(mission_file, "--vehicle-url", "udpin://127.0.0.1:0",
                      "--target-url", "udpin://127.0.0.1:0", "--autopilot", "ardupilot",
                      "--loss", "0.1", "--latency-ms", "5", "--target-dropout", "1:2",
                      "--target-dropout", "3:4", "--seed", "3")
    assert stop_process(proc, signal.SIGTERM) == 0
    rest = proc.stderr.read()
    assert proc.stdout.read() == ""
    [line] = [ln for ln in rest.splitlines() if ln.startswith("sitl summary: ")]
    summary = json.loads(line.removeprefix("sitl summary: "))
    assert summary["autopilot"] == "ardupilot" and summary["mode"] == "LOITER"


@pytest.mark.parametrize("args", [
    ["--vehicle-url", "udpout://10.0.0.1:14540"], ["--loss", "2"], ["--latency-ms", "-3"],
    ["--target-dropout", "5:2"], ["--target-dropout", "5"], ["--autopilot", "inav"],
    ["--start", "orbit"], ["--seed", "-1"],
])
def test_cli_bad_flags_exit_2(mission_file, args):
    proc = subprocess.run([str(PARNAV), "sitl", str(mission_file), *args], capture_output=True,
                          text=True, timeout=CLI_TIMEOUT_S)
    assert proc.returncode == 2, proc.stderr
    assert "error" in proc.stderr and "Traceback" not in proc.stderr


def test_cli_bad_mission_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\n")
    proc = subprocess.run([str(PARNAV), "sitl", str(bad)], capture_output=True, text=True,
                          timeout=CLI_TIMEOUT_S)
    assert proc.returncode == 2 and "vehicles" in proc.stderr


def test_cli_port_in_use_is_a_runtime_failure(mission_file):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        proc = subprocess.run([str(PARNAV), "sitl", str(mission_file), "--vehicle-url",
                               f"udpin://127.0.0.1:{port}"], capture_output=True, text=True,
                              timeout=CLI_TIMEOUT_S)
    assert proc.returncode == 1 and "cannot open a socket" in proc.stderr
