"""End to end: a MAVSDK 4 client (tests/helpers/mavsdk_client.py, no parnav code) flies
``parnav sitl`` over real loopback UDP, both as PX4 and as ArduPilot."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from helpers.paths import ROOT
from helpers.sitl import free_udp_port, stop_process
from sitl_process import start_sitl

pytestmark = pytest.mark.realtime  # processes on the real clock (conftest.py)

CLIENT = ROOT / "tests" / "helpers" / "mavsdk_client.py"


# a starved client can leave gaps in its setpoint stream, and PX4 (like the harness) then
# refuses OFFBOARD: that depends on scheduling, not on the harness, so such a flight is
# flown again on a fresh harness (at most FLIGHTS times); every check runs on the last one
FLIGHTS = 3


def _fly(mission_file, autopilot: str) -> tuple[dict, subprocess.CompletedProcess, int, str]:
    port = free_udp_port()
    sitl = start_sitl(mission_file, "--autopilot", autopilot, "--start", "ground",
                      "--vehicle-url", f"udpout://127.0.0.1:{port}",
                      "--target-url", "udpin://127.0.0.1:0")
    try:
        client = subprocess.run(
            [sys.executable, str(CLIENT), f"udpin://127.0.0.1:{port}", "--autopilot", autopilot,
             "--north", "2", "--east", "1", "--seconds", "3"],
            capture_output=True, text=True, timeout=300)
    finally:
        rc = stop_process(sitl)
    report = json.loads(client.stdout.strip().splitlines()[-1])
    return report, client, rc, sitl.stderr.read()


@pytest.mark.timeout(900)
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_mavsdk_arms_takes_off_and_flies_offboard_velocity(mission_file, autopilot):
    for _ in range(FLIGHTS):
        report, client, rc, stderr = _fly(mission_file, autopilot)
        if report["ok"]:
            break
    assert report["ok"], (report, client.stderr[-2000:])
    assert report["direction_cos"] > 0.98
    # offboard.stop() asks PX4 for AUTO.LOITER and ArduPilot for BRAKE: MAVSDK says HOLD
    assert report["final_mode"] == "HOLD"
    # first-order lag of 0.3 s: |v| (T - tau) = 2.236 * 2.7 = 6.04 m for 6.71 m commanded
    assert report["distance_m"] == pytest.approx(6.04, abs=0.4)
    assert rc == 0
    summary = json.loads(stderr.split("sitl summary: ", 1)[1])
    c = summary["vehicle"]
    assert c["setpoints_received"] > 40 and c["rejected"] == 0 and c["handler_errors"] == 0
    assert c["commands_acked"] == c["commands_received"]
    assert summary["mode"] == ("LOITER" if autopilot == "px4" else "BRAKE")
