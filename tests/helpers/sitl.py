"""Helpers for the SITL harness tests: a virtual-clock rig around the autopilot core,
test missions written as YAML, free loopback ports and bounded subprocess I/O."""

from __future__ import annotations

import math
import os
import select
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance.limits import RateLimits
from sitl_harness.autopilot import AutopilotConfig, SimulatedAutopilot
from sitl_harness.models.vehicle import VehicleState

CLIENT_SYS, CLIENT_COMP = 245, 190
PARNAV = Path(sys.executable).with_name("parnav")
NAN = math.nan


class Rig:
    """Drives a :class:`SimulatedAutopilot` on a virtual clock, through the wire format:
    every message the test sends and every message the core emits is packed and parsed
    by pymavlink, so an invalid field type fails here as it would on a socket."""

    def __init__(self, ap: SimulatedAutopilot, dt: float = 0.01, wire: bool = True) -> None:
        self.ap = ap
        self.dt = dt
        self.now = 0.0
        self.wire = wire
        self._client = mavlink.MAVLink(None, CLIENT_SYS, CLIENT_COMP)
        self._to_ap = self._parser()
        self._packer = mavlink.MAVLink(None, ap.config.system_id, ap.config.component_id)
        self._from_ap = self._parser()
        self.out: list[tuple[float, mavlink.MAVLink_message]] = []
        self.collect(ap.tick(self.now))

    @staticmethod
    def _parser() -> mavlink.MAVLink:
        p = mavlink.MAVLink(None, 0, 0)
        p.robust_parsing = True
        return p

    def collect(self, msgs) -> list:
        got = []
        for m in msgs:
            if self.wire:
                buf = m.pack(self._packer)
                self._packer.seq = (self._packer.seq + 1) % 256
                parsed = self._from_ap.parse_buffer(buf)
                assert parsed and len(parsed) == 1 and parsed[0].get_type() == m.get_type(), m
                m = parsed[0]
            got.append(m)
            self.out.append((self.now, m))
        return got

    def send(self, msg: mavlink.MAVLink_message) -> list:
        """Deliver one client message now; the core's immediate replies."""
        buf = msg.pack(self._client)
        self._client.seq = (self._client.seq + 1) % 256
        for m in self._to_ap.parse_buffer(buf) or []:
            self.ap.receive(m, self.now)
        return self.collect(self.ap.take_outgoing())

    def command(self, command: int, *params: float, target=(1, 1)) -> int | None:
        p = [*params, *([0.0] * (7 - len(params)))]
        replies = self.send(mavlink.MAVLink_command_long_message(*target, command, 0, *p))
        acks = [m for m in replies if m.get_type() == "COMMAND_ACK" and m.command == command]
        assert len(acks) <= 1
        return acks[0].result if acks else None

    def setpoint(self, v_ned=(0.0, 0.0, 0.0), yaw: float = 0.0, mask: int = 3527,
                 p_ned=(0.0, 0.0, 0.0), frame: int = 1, yaw_rate: float = 0.0,
                 target=(1, 1)) -> None:
        self.send(mavlink.MAVLink_set_position_target_local_ned_message(
            0, *target, frame, mask, *p_ned, *v_ned, 0.0, 0.0, 0.0, yaw, yaw_rate))

    def run(self, seconds: float, each=None, every_s: float | None = None) -> None:
        """Advance the clock; ``each(rig)`` is called every ``every_s`` (default each tick)."""
        n = round(seconds / self.dt)
        k_every = 1 if every_s is None else max(1, round(every_s / self.dt))
        for i in range(n):
            self.now = round(self.now + self.dt, 9)
            if each is not None and (i + 1) % k_every == 0:
                each(self)
            self.collect(self.ap.tick(self.now))

    def run_until(self, predicate, timeout_s: float) -> float:
        t_end = self.now + timeout_s
        while self.now < t_end:
            self.run(self.dt)
            if predicate(self.ap):
                return self.now
        raise AssertionError(f"condition not reached within {timeout_s} s (mode {self.ap.mode})")

    def of_type(self, kind: str, since: float = -1.0) -> list:
        return [m for t, m in self.out if m.get_type() == kind and t > since]


def make_autopilot(dialect: str = "px4", start: str = "air", p=(0.0, 0.0, 20.0),
                   heading: float = 0.0, limits: RateLimits | None = None,
                   **cfg) -> SimulatedAutopilot:
    state = VehicleState.initial(np.array(p, dtype=float), 5.0, 0.0, heading)
    config = AutopilotConfig(dialect=dialect, limits=limits or RateLimits(0.0, 20.0), **cfg)
    return SimulatedAutopilot(state, config, start=start)


@pytest.fixture
def rig_factory():
    def make(dialect: str = "px4", start: str = "air", wire: bool = True, **kw) -> Rig:
        return Rig(make_autopilot(dialect, start, **kw), wire=wire)

    return make


# ---------------------------------------------------------------- end-to-end helpers
MISSION_YAML = """\
name: sitl_test
sample_time: 0.05
max_time: 60
vehicles:
  - name: v1
    position: [0, 0, 20]
    speed: 8
    limits:
      v_max: 10
target:
  position: [100, 50, 30]
  speed: 3
  heading: 0.5
  measurement:
    rate_hz: 10
link:
  origin: [47.397742, 8.545594, 488.0]
"""


@pytest.fixture
def mission_file(tmp_path: Path) -> Path:
    path = tmp_path / "sitl_test.yaml"
    path.write_text(MISSION_YAML)
    return path


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


_PENDING: dict[int, bytes] = {}  # bytes read past the last line, per pipe


def read_until(proc: subprocess.Popen, stream, needle: str, timeout_s: float,
               seen: list[str]) -> bool:
    """Read lines of ``stream`` (a pipe of ``proc``) until one contains ``needle``.

    Reads the file descriptor directly (``os.read`` after ``select``), so no line can
    hide in a Python-side buffer while ``select`` reports the pipe as empty.
    """
    deadline = time.monotonic() + timeout_s
    fd = stream.fileno()
    buf = _PENDING.pop(fd, b"")
    try:
        while True:
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                text = line.decode(errors="replace")
                seen.append(text)
                if needle in text:
                    return True
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            ready, _, _ = select.select([fd], [], [], min(0.2, left))
            if not ready:
                if proc.poll() is not None:
                    return False
                continue
            chunk = os.read(fd, 65536)
            if not chunk:
                return False
            buf += chunk
    finally:
        if buf:
            _PENDING[fd] = buf


def start_sitl(mission: Path, *args: str) -> subprocess.Popen:
    """``parnav sitl`` as a subprocess, after its ``ready`` line (fails the test if late)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([str(PARNAV), "sitl", str(mission), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    seen: list[str] = []
    if not read_until(proc, proc.stderr, "ready", 20.0, seen):
        stop_process(proc)
        pytest.fail(f"parnav sitl did not print ready: {seen}")
    assert seen[-1] == "ready"
    return proc


def stop_process(proc: subprocess.Popen, sig: int | None = None, timeout_s: float = 10.0) -> int:
    """Signal ``proc`` (SIGINT by default), wait bounded, kill if needed; its exit status."""
    import signal as _signal

    if proc.poll() is None:
        proc.send_signal(_signal.SIGINT if sig is None else sig)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)
    return proc.returncode
