"""End to end: MAVProxy (a ground station, not our code) connects to ``parnav sitl``,
reads the mode, arms, changes mode and sees the automatic disarm after landing."""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import pytest
from helpers.sitl import PARNAV, free_udp_port, read_until, stop_process
from sitl_process import start_sitl

pytestmark = pytest.mark.realtime  # processes on the real clock (conftest.py)

MAVPROXY = PARNAV.with_name("mavproxy.py")


class MavProxy:
    def __init__(self, port: int, workdir: Path) -> None:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(
            [str(MAVPROXY), f"--master=udpin:127.0.0.1:{port}", "--no-state",
             "--default-modules=arm,mode,cmdlong"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            cwd=workdir, env=env)
        self.seen: list[str] = []

    def expect(self, needle: str, timeout_s: float = 60.0) -> None:
        if not read_until(self.proc, self.proc.stdout, needle, timeout_s, self.seen):
            pytest.fail(f"MAVProxy never printed {needle!r}: {self.seen[-30:]}")

    def cmd(self, line: str) -> None:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.cmd("exit")
                self.proc.wait(5.0)
            except (BrokenPipeError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(5.0)


# MAVProxy's "mode NAME" is broken for PX4 with this pymavlink (it hands px4_map's tuple to
# set_mode_px4: "required argument is not a float"), so PX4 modes go as a raw
# MAV_CMD_DO_SET_MODE with the cmdlong module, exactly what a PX4 ground station sends.
PX4_TAKEOFF, PX4_LAND = "long DO_SET_MODE 1 4 2", "long DO_SET_MODE 1 4 6"


@pytest.mark.timeout(600)
@pytest.mark.parametrize(("autopilot", "to_other", "other", "after", "to_land"), [
    ("px4", PX4_TAKEOFF, "TAKEOFF", "Mode LOITER", PX4_LAND),  # climbs, holds, lands
    ("ardupilot", "mode GUIDED", "GUIDED", None, "mode LAND"),  # lands where it stands
], ids=["px4", "ardupilot"])
def test_mavproxy_reads_the_mode_arms_and_sees_landing(mission_file, tmp_path, autopilot,
                                                       to_other, other, after, to_land):
    if not MAVPROXY.exists():
        pytest.fail("MAVProxy is not installed in the venv (pip install MAVProxy)")
    port = free_udp_port()
    sitl = start_sitl(mission_file, "--autopilot", autopilot, "--start", "ground",
                      "--vehicle-url", f"udpout://127.0.0.1:{port}",
                      "--target-url", "udpin://127.0.0.1:0")
    mp = MavProxy(port, tmp_path)
    try:
        mp.expect("online system 1", 150.0)  # MAVProxy's start: slow on a loaded machine
        mp.expect("Mode LOITER")  # decoded from our heartbeat with pymavlink's tables
        time.sleep(0.5)
        mp.cmd("arm throttle")
        mp.expect("ARMED")
        mp.cmd(to_other)
        mp.expect(f"Mode {other}")
        if after:
            mp.expect(after)  # PX4 take-off done: back in hold, 2.5 m up
        mp.cmd(to_land)
        n = len(mp.seen)
        mp.expect("DISARMED", 60.0)  # touchdown, then COM_DISARM_LAND / DISARM_DELAY
        if not any("Mode LAND" in line for line in mp.seen[n:]):
            mp.expect("Mode LAND", 30.0)  # same heartbeat, printed after DISARMED
    finally:
        mp.close()
        rc = stop_process(sitl)
    assert rc == 0
    assert any("COMPONENT_ARM_DISARM: ACCEPTED" in line for line in mp.seen)
