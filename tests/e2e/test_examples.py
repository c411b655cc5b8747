"""Every script in examples/ runs as a user would run it, and says what it should."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from helpers.paths import EXAMPLES, ROOT


def run_example(name: str, *args: str, timeout_s: float = 600.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(EXAMPLES / name), *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout_s, check=False)


def test_every_example_has_a_test():
    tested = {"nav_step.py", "simulate.py", "fly_the_harness.py", "campaign.py",
              "obstacle_map.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_one_nav_step_gives_a_setpoint_at_the_mission_speed():
    out = run_example("nav_step.py")
    assert out.returncode == 0, out.stderr
    assert "law parallel" in out.stdout
    ned = next(line for line in out.stdout.splitlines() if line.startswith("setpoint NED"))
    enu = next(line for line in out.stdout.splitlines() if line.startswith("setpoint ENU"))
    v_ned = [float(x) for x in ned.split("[")[1].rstrip("]").split()]
    v_enu = [float(x) for x in enu.split("[")[1].rstrip("]").split()]
    # one conversion: north = y, east = x, down = -z
    assert v_ned == pytest.approx([v_enu[1], v_enu[0], -v_enu[2]], abs=1e-4)


def test_simulate_compares_the_four_laws():
    out = run_example("simulate.py")
    assert out.returncode == 0, out.stderr
    rows = {line.split()[0]: line.split() for line in out.stdout.splitlines()[1:]}
    assert set(rows) == {"parallel", "ppn", "apn", "pure_pursuit"}
    assert rows["parallel"][1] == "True"  # the demo mission is intercepted by parallel nav
    assert float(rows["parallel"][3]) >= 1.0  # never faster than the oracle


def test_obstacle_map_agrees_with_brute_force():
    out = run_example("obstacle_map.py")
    assert out.returncode == 0, out.stderr
    assert "occupied cells" in out.stdout and "clearance at" in out.stdout


def test_a_small_campaign_summarises_its_runs():
    out = run_example("campaign.py", str(ROOT / "config/missions/noisy/demo_noisy.yaml"), "12")
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["runs"] == 12
    assert 0.0 <= summary["intercept_rate"] <= 1.0


def test_the_companion_flies_the_harness_from_python():
    # a real-time flight: on a loaded machine the setpoint stream may start too slowly
    # for the harness's PX4 rule (about 1 s of stream above 2 Hz before OFFBOARD), and
    # the companion then reports offboard_refused and exits 1; that is flown again, up
    # to three times; any other outcome fails at once
    for _ in range(3):
        out = run_example("fly_the_harness.py", timeout_s=600.0)
        outcome = json.loads(out.stdout)["outcome"] if out.stdout.strip() else None
        if outcome != "offboard_refused":
            break
    assert out.returncode == 0, out.stdout + out.stderr
    assert outcome == "intercepted"
