"""``parnav sitl`` and ``parnav run`` as separate processes, and ``parnav demo``."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import jsonschema
import pytest
from helpers.paths import ROOT
from referencing import Registry, Resource

pytestmark = pytest.mark.realtime  # processes on the real clock (conftest.py)

PARNAV = Path(sys.executable).with_name("parnav")
# a loaded machine takes tens of seconds to start a `parnav` process (imports): every
# wait on one is bounded generously
START_TIMEOUT_S = 150.0
SCHEMAS = ROOT / "docs" / "spec" / "schemas"

SHORT = """
name: short
sample_time: 0.05
max_time: 60
capture_radius: 1.0
vehicles:
  - name: v1
    position: [0, 0, 30]
    speed: 12
target:
  position: [120, 80, 40]
  speed: 3
"""


def run_validator():
    resources = [(p.name, Resource.from_contents(json.loads(p.read_text())))
                 for p in SCHEMAS.glob("*.schema.json")]
    return jsonschema.Draft202012Validator(
        json.loads((SCHEMAS / "run.schema.json").read_text()),
        registry=Registry().with_resources(resources))


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_sitl(mission: Path, vport: int, tport: int, *extra: str) -> subprocess.Popen:
    proc = subprocess.Popen(
        [str(PARNAV), "sitl", str(mission), "--vehicle-url", f"udpout://127.0.0.1:{vport}",
         "--target-url", f"udpout://127.0.0.1:{tport}", *extra],
        stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if line.strip() == "ready":
            return proc
        if not line and proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError("parnav sitl did not print ready")


def stop(proc: subprocess.Popen) -> str:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    return err


@pytest.mark.timeout(600)
def test_separate_processes_intercept(tmp_path):
    mission = tmp_path / "short.yaml"
    mission.write_text(SHORT)
    vport, tport = free_port(), free_port()
    sitl = start_sitl(mission, vport, tport)
    try:
        out = subprocess.run(
            [str(PARNAV), "run", str(mission), "--vehicle", f"udpin://127.0.0.1:{vport}",
             "--target", f"udpin://127.0.0.1:{tport}", "--json", "--log", str(tmp_path / "log")],
            capture_output=True, text=True, timeout=300)
    finally:
        err = stop(sitl)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    run_validator().validate(summary)
    assert summary["vehicles"][0]["intercepted"] is True
    # the loop's real-time rate (50 Hz asked) is what the machine's load leaves it: 21 Hz
    # seen on a loaded 2-core machine; the intercept above is the behaviour
    assert summary["link"]["setpoints_sent"] > 100 and summary["link"]["rate_hz"] > 10
    harness = json.loads(err.split("sitl summary: ", 1)[1].splitlines()[0])
    assert harness["mode"] == "LOITER"  # the companion left the vehicle in hold
    assert (tmp_path / "log" / "flight.jsonl").stat().st_size > 0
    assert (tmp_path / "log" / "flight.tlog").stat().st_size > 0


@pytest.mark.timeout(600)
def test_sigint_commands_hold_and_exits_0(tmp_path):
    mission = tmp_path / "short.yaml"
    mission.write_text(SHORT.replace("speed: 3", "speed: 11.5"))  # a long chase
    vport, tport = free_port(), free_port()
    sitl = start_sitl(mission, vport, tport)
    try:
        run = subprocess.Popen(
            [str(PARNAV), "run", str(mission), "--vehicle", f"udpin://127.0.0.1:{vport}",
             "--target", f"udpin://127.0.0.1:{tport}", "--json", "--log", str(tmp_path / "log")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        log = tmp_path / "log" / "flight.jsonl"
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:  # wait until it is engaged
            if log.exists() and '"engaged"' in log.read_text():
                break
            time.sleep(0.2)
        time.sleep(1.0)
        run.send_signal(signal.SIGINT)
        out, errtext = run.communicate(timeout=120)
    finally:
        err = stop(sitl)
    assert run.returncode == 0, errtext
    summary = json.loads(out)
    assert summary["outcome"] == "stopped_by_signal"
    harness = json.loads(err.split("sitl summary: ", 1)[1].splitlines()[0])
    assert harness["mode"] == "LOITER"
    last = json.loads(log.read_text().splitlines()[-1])
    assert last["summary"]["outcome"] == "stopped_by_signal"  # log flushed with a summary


@pytest.mark.timeout(600)
def test_no_vehicle_is_a_runtime_failure(tmp_path):
    mission = tmp_path / "short.yaml"
    mission.write_text(SHORT)
    out = subprocess.run(
        [str(PARNAV), "run", str(mission), "--vehicle", f"udpin://127.0.0.1:{free_port()}",
         "--target", f"udpin://127.0.0.1:{free_port()}", "--json", "--connect-timeout", "2"],
        capture_output=True, text=True, timeout=300)
    assert out.returncode == 1, out.stderr
    assert "vehicle" in out.stderr and "Traceback" not in out.stderr
