"""The loader proves a mission can be flown (issue 14; docs/spec/mission-format.md,
"What the loader proves"): budgets, physical bounds, map files, horizons, starts."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from helpers.paths import MAPS, MISSIONS, ROOT

from companion.mission.bounds import PHYSICAL_BOUNDS
from companion.mission.budget import (
    MAX_LOG_BYTES,
    MAX_MAP_CELLS,
    MAX_MEASUREMENT_RATE_HZ,
    MAX_MEASUREMENTS,
    MAX_MEMORY_BYTES,
    MAX_STEPS,
    FlightBudget,
    flight_budget,
)
from companion.mission.loader import MissionError, Problem, load_mission, parse_mission_text
from companion.mission.model import Mission
from obstacles.decomposition import decompose
from obstacles.octomap_file import write_bt
from obstacles.primitives import Box
from sitl_harness.models.target import TargetTrajectory

KEY = "0123456789abcdef" * 4

BASE = """\
name: t
sample_time: 0.05
max_time: 60
vehicles:
  - name: v1
    position: [0, 0, 10]
    speed: 20
target:
  position: [200, 0, 10]
  speed: 10
  heading: "0.1*sin(t)"
"""


def problems_of(text: str, base_dir: Path | None = None) -> list[Problem]:
    with pytest.raises(MissionError) as info:
        parse_mission_text(text, file="m.yaml", base_dir=base_dir)
    return info.value.problems


def one_problem(text: str, key: str, base_dir: Path | None = None) -> Problem:
    problems = problems_of(text, base_dir)
    mine = [p for p in problems if p.key_path == key]
    assert mine, f"no problem at {key}: " + "\n".join(map(str, problems))
    return mine[0]


def write_map(path: Path, center: tuple[float, float, float] = (100.0, 0.0, 10.0)) -> Path:
    """A real OctoMap file: one 4 m box at ``center``, 1 m cells."""
    c = np.array(center)
    box = Box(c, np.array([4.0, 4.0, 4.0]))
    return write_bt(decompose([box], 1.0, bounds_m=[c - 10, c + 10]), path)


# ----------------------------------------------------------------- budgets


def test_a_map_of_a_trillion_cells_is_refused_without_building_it() -> None:
    text = BASE + """\
obstacles:
  - sphere: {center: [100, 50, 10], radius: 250}
map:
  resolution: 0.01
  bounds: [[-300, -300, -300], [300, 300, 300]]
"""
    tracemalloc.start()
    try:
        problem = one_problem(text, "map.resolution")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert "cells" in problem.message and f"{MAX_MAP_CELLS:,}" in problem.message
    assert problem.line == 15
    assert peak < 20 * 1024 * 1024  # the real decomposition would need terabytes


def test_bounds_outside_octomaps_range_at_the_resolution_are_refused() -> None:
    text = BASE + """\
obstacles:
  - sphere: {center: [100, 50, 10], radius: 2}
map:
  resolution: 0.01
  bounds: [[-900000, -300, -300], [300, 300, 300]]
"""
    assert "range" in one_problem(text, "map.bounds").message


def test_measurement_rate_is_bounded() -> None:
    text = BASE + "  measurement: {rate_hz: 1e9}\n"
    problem = one_problem(text, "target.measurement.rate_hz")
    assert f"{MAX_MEASUREMENT_RATE_HZ:g}" in problem.message


def test_measurement_count_is_bounded() -> None:
    text = BASE.replace("max_time: 60", "max_time: 5000") + "  measurement: {rate_hz: 1000}\n"
    assert "measurements" in one_problem(text, "target.measurement.rate_hz").message


def test_ten_million_steps_are_refused() -> None:
    text = BASE.replace("sample_time: 0.05", "sample_time: 0.001").replace(
        "max_time: 60", "max_time: 10000")
    problem = one_problem(text, "sample_time")
    assert "steps" in problem.message and f"{MAX_STEPS:,}" in problem.message


def test_the_daemons_steps_are_bounded() -> None:
    """The daemon steps at link.setpoint_rate_hz (50 Hz by default), not at sample_time:
    1e5 steps of 1 s are 5e6 daemon steps."""
    text = BASE.replace("sample_time: 0.05", "sample_time: 1").replace(
        "max_time: 60", "max_time: 100000")
    problem = one_problem(text, "link.setpoint_rate_hz")
    assert "daemon steps" in problem.message


def test_the_log_size_is_bounded() -> None:
    """1e6 steps are allowed for one vehicle, not for four (2.4 GB of rows)."""
    long = BASE.replace("sample_time: 0.05", "sample_time: 0.01").replace(
        "max_time: 60", "max_time: 10000")
    parse_mission_text(long)
    fleet = long.replace("vehicles:\n", "vehicles:\n" + "".join(
        f"  - {{name: w{i}, position: [0, {5 * i + 5}, 10], speed: 20}}\n" for i in range(3)))
    assert "log" in one_problem(fleet, "max_time").message


def test_the_budget_of_a_mission_is_printable() -> None:
    budget = flight_budget(load_mission(MISSIONS / "obstacles" / "bt_pillars.yaml"))
    assert isinstance(budget, FlightBudget)
    d = json.loads(json.dumps(budget.as_dict()))
    assert d["steps"] == 1800 and d["vehicles"] == 1 and d["map_file_voxels"] > 0
    assert d["link_steps"] == 90 * 50  # link.setpoint_rate_hz defaults to 50 Hz
    assert d["measurement_rate_hz"] == pytest.approx(20.0)
    assert d["limits"]["steps"] == MAX_STEPS
    assert d["memory_bytes"] > 0 and d["log_bytes"] > 0
    assert budget.problems() == []


@pytest.mark.parametrize("path", sorted(MISSIONS.rglob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_mission_loads_within_its_budget(path: Path) -> None:
    mission = load_mission(path)
    assert flight_budget(mission).problems() == []
    assert mission.warnings == ()


def _leaves(mission: Mission) -> int:
    spec = mission.map
    d = decompose(mission.obstacles, spec.resolution_m if spec else 1.0,
                  bounds_m=spec.bounds_m if spec else None,
                  bt_file=spec.file if spec else None)
    return d.n_occupied + d.n_free


@pytest.mark.parametrize("name", ["bt_pillars", "forest", "wall_gap"])
def test_the_cell_estimate_bounds_the_real_map(name: str) -> None:
    """docs/spec/mission-format.md: the estimate is an upper bound of the built cells,
    and for the shipped maps within 10 times of them."""
    mission = load_mission(MISSIONS / "obstacles" / f"{name}.yaml")
    estimate, built = flight_budget(mission).map_cells, _leaves(mission)
    assert built <= estimate <= 10 * built


@pytest.mark.parametrize("seed", range(6))
def test_the_cell_estimate_bounds_random_scenes(seed: int, tmp_path: Path) -> None:
    """Random spheres, boxes and cylinders, some across the workspace's edge, at random
    resolutions, with and without a map file: never more cells than the estimate."""
    rng = np.random.default_rng(seed)
    lines = ["obstacles:"]
    for _ in range(int(rng.integers(1, 6))):
        c = [f"{x:.2f}" for x in rng.uniform([-30, -30, 0], [30, 30, 30])]
        kind = rng.integers(3)
        a, b, h = rng.uniform(0.3, 12, 3)
        if kind == 0:
            lines.append(f"  - sphere: {{center: [{', '.join(c)}], radius: {a:.2f}}}")
        elif kind == 1:
            lines.append(f"  - box: {{center: [{', '.join(c)}], size: [{a:.2f}, {b:.2f}, "
                         f"{h:.2f}]}}")
        else:
            lines.append(f"  - cylinder: {{center: [{', '.join(c)}], radius: {a:.2f}, "
                         f"height: {h:.2f}}}")
    res = float(rng.choice([0.5, 0.7, 1.0, 1.5]))
    lines += ["map:", f"  resolution: {res}", "  bounds: [[-35, -35, -5], [35, 35, 35]]"]
    if seed % 2:
        write_map(tmp_path / "m.bt", center=(34.0, 0.0, 10.0))  # crosses the edge at x = 35
        lines.append("  file: m.bt")
    text = BASE.replace("[0, 0, 10]", "[-100, -100, 100]").replace("[200, 0, 10]",
                                                                  "[100, 100, 100]")
    path = tmp_path / "scene.yaml"
    path.write_text(text + "\n".join(lines) + "\n")
    mission = load_mission(path)
    assert _leaves(mission) <= flight_budget(mission).map_cells


# ------------------------------------------------------------ physical bounds

BOUND_CASES = [
    ("    speed: 20", "    speed: 1e308", "vehicles[0].speed"),
    ("    speed: 20", "    speed: 20\n    limits: {v_max: 1e300}", "vehicles[0].limits.v_max"),
    ("    speed: 20", "    speed: 20\n    radius: 1e300", "vehicles[0].radius"),
    ("    speed: 20", "    speed: 20\n    dynamics: {max_accel: 1e30}",
     "vehicles[0].dynamics.max_accel"),
    ("    speed: 20", "    speed: 20\n    limits: {M1: 1e30}", "vehicles[0].limits.M1"),
    ("  speed: 10", "  speed: 1e308", "target.speed"),
    ("  position: [200, 0, 10]", "  position: [1e300, 0, 10]", "target.position[0]"),
    ("max_time: 60", "max_time: 60\ncapture_radius: 1e300", "capture_radius"),
    ("max_time: 60", "max_time: 60\nlink: {setpoint_rate_hz: 1e9}", "link.setpoint_rate_hz"),
]


@pytest.mark.parametrize("old, new, key", BOUND_CASES, ids=[c[2] for c in BOUND_CASES])
def test_absurd_numbers_are_refused(old: str, new: str, key: str) -> None:
    assert "must be at most" in one_problem(BASE.replace(old, new, 1), key).message


@pytest.mark.parametrize("command", ["validate", "simulate"])
def test_a_speed_of_1e308_exits_2_before_anything_flies(command: str, tmp_path: Path) -> None:
    """It used to fly, exit 0 and print NaN and Infinity in the --json summary."""
    path = tmp_path / "fast.yaml"
    path.write_text(BASE.replace("    speed: 20", "    speed: 1e308\n    limits: {v_max: 1e308}"))
    parnav = Path(sys.executable).with_name("parnav")
    proc = subprocess.run([str(parnav), command, str(path), "--json"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert f"{path}:7: vehicles[0].speed: must be at most 1000 m/s in magnitude (got 1e+308)" \
        in proc.stderr
    assert "NaN" not in proc.stdout and "Infinity" not in proc.stdout


def test_unlimited_still_means_infinity() -> None:
    m = parse_mission_text(BASE.replace("    speed: 20", "    speed: 20\n    limits: {M1: .inf}"))
    assert m.vehicles[0].limits is not None and m.vehicles[0].limits.M1_rad_s == float("inf")


# ---------------------------------------------------------------- map files


@pytest.mark.parametrize("damage", ["garbage", "truncated", "header_only", "huge_resolution"])
def test_a_damaged_map_file_is_refused(damage: str, tmp_path: Path) -> None:
    good = (MAPS / "pillars.bt").read_bytes()
    if damage == "garbage":
        data = good[:200] + bytes(range(256)) * 20
    elif damage == "truncated":
        data = good[: len(good) // 3]
    elif damage == "header_only":
        data = b"# Octomap OcTree binary file\nid OcTree\nsize 99999999\nres 0.1\ndata\n"
    else:
        data = good.replace(b"\nres 1.0\n", b"\nres 1e300\n")
    (tmp_path / "bad.bt").write_bytes(data)
    text = BASE + "map:\n  file: bad.bt\n  bounds: [[-10, -10, 0], [300, 10, 40]]\n"
    problem = one_problem(text, "map.file", base_dir=tmp_path)
    assert "bad.bt" in problem.message and problem.line == 13


LOOPBACK = "127.0.0.1:9"  # nothing listens: nothing may be sent before the refusal anyway


@pytest.mark.parametrize("command, flags", [
    ("validate", []),
    ("simulate", ["--json"]),
    ("sitl", ["--vehicle-url", f"udpout://{LOOPBACK}", "--target-url", f"udpout://{LOOPBACK}"]),
    ("run", ["--vehicle", f"udpout://{LOOPBACK}", "--target", "udpin://127.0.0.1:0",
             "--connect-timeout", "2"]),
])
def test_every_subcommand_refuses_a_corrupt_map_file_with_exit_2(
        command: str, flags: list[str], tmp_path: Path) -> None:
    """A corrupt .bt used to pass validate and end run / sitl with exit 1."""
    (tmp_path / "bad.bt").write_bytes((MAPS / "pillars.bt").read_bytes()[:400])
    path = tmp_path / "m.yaml"
    path.write_text(BASE + "map:\n  file: bad.bt\n  bounds: [[-10, -10, 0], [300, 10, 40]]\n")
    parnav = Path(sys.executable).with_name("parnav")
    proc = subprocess.run([str(parnav), command, str(path), *flags], capture_output=True,
                          text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert f"{path}:13: map.file: not a readable OctoMap .bt file (bad.bt)" in proc.stderr


def test_a_good_map_file_is_read_at_load(tmp_path: Path) -> None:
    write_map(tmp_path / "good.bt")
    text = BASE + "map:\n  file: good.bt\n"
    m = parse_mission_text(text, base_dir=tmp_path)
    assert flight_budget(m).map_file_voxels > 0


# ----------------------------------------------------------------- horizons


def test_a_target_angle_that_overflows_later_is_refused() -> None:
    """exp(100*t) is finite at t = 0 and overflows at t = 7.1 s: refused at load, not by
    the daemon's target model after engaging."""
    problem = one_problem(BASE.replace('"0.1*sin(t)"', '"exp(100*t)"'), "target.heading")
    assert "not finite at t = 7.1 s (k = 142)" in problem.message
    assert problem.line == 11


def test_a_vehicle_los_angle_non_finite_mid_flight_is_refused() -> None:
    los = '    speed: 20\n    guidance: {los_pitch: "sqrt(3.01 - t)"}'
    text = BASE.replace("    speed: 20", los)
    problem = one_problem(text, "vehicles[0].guidance.los_pitch")
    assert "t = 3.05 s" in problem.message


def test_a_los_angle_of_k_is_checked_on_the_daemons_steps_too() -> None:
    """sqrt(40 - k) is finite for the simulator's 30 steps of 0.1 s, not for the
    daemon's 150 steps at 50 Hz over the same 3 s."""
    los = '    speed: 20\n    guidance: {los_yaw: "sqrt(40 - k)"}'
    text = BASE.replace("sample_time: 0.05", "sample_time: 0.1").replace(
        "max_time: 60", "max_time: 3").replace("    speed: 20", los)
    problems = [p for p in problems_of(text) if p.key_path == "vehicles[0].guidance.los_yaw"]
    assert len(problems) == 1
    assert "not finite at t = 0.82 s (k = 41)" in problems[0].message


def test_the_target_is_checked_as_far_as_its_model_computes() -> None:
    """The target model computes ahead (doubling, up to twice the steps asked for):
    ``exp(t)`` is finite to t = 420 s, yet a 420 s flight fails in the model, which has
    computed to t = 819 s. The loader refuses it."""
    text = BASE.replace("max_time: 60", "max_time: 420").replace('"0.1*sin(t)"', '"exp(t)"')
    assert "not finite" in one_problem(text, "target.heading").message
    expr = parse_mission_text(BASE.replace('"0.1*sin(t)"', '"exp(t)"')).target.heading
    trajectory = TargetTrajectory(np.zeros(3), 10.0, 0.05, varpi_fn=expr)
    with pytest.raises(ValueError, match="not finite"):
        for k in range(int(420 / 0.05) + 1):  # the steps of a 420 s flight, in order
            trajectory.p_at(k)


def test_finite_angles_over_the_horizon_are_accepted() -> None:
    m = parse_mission_text(BASE.replace('"0.1*sin(t)"', '"exp(t)"'))  # e**120 at most
    assert m.target.heading.uses_t


# ------------------------------------------------------------------- starts

START_CASES = [
    ("  - sphere: {center: [0, 0, 12], radius: 3}", "vehicles[0].position", "obstacles[0]"),
    # the vehicle's centre is 0.3 m outside the box, its sphere (0.5 m) is not
    ("  - box: {center: [0, 0, 5], size: [4, 4, 9.4]}", "vehicles[0].position", "sphere"),
    ("  - cylinder: {center: [200, 0, 0], radius: 1, height: 40}", "target.position",
     "obstacles[0]"),
]


@pytest.mark.parametrize("obstacle, key, words", START_CASES, ids=["sphere", "box", "target"])
def test_a_start_inside_an_obstacle_is_refused(obstacle: str, key: str, words: str) -> None:
    problem = one_problem(BASE + "obstacles:\n" + obstacle + "\n", key)
    assert "starts inside" in problem.message and words in problem.message


def test_a_start_inside_a_map_file_voxel_is_refused(tmp_path: Path) -> None:
    write_map(tmp_path / "m.bt", center=(200.0, 0.0, 10.0))
    problem = one_problem(BASE + "map:\n  file: m.bt\n", "target.position", base_dir=tmp_path)
    assert "voxel of map.file" in problem.message


def test_a_start_clear_of_obstacles_is_accepted() -> None:
    parse_mission_text(BASE + "obstacles:\n  - box: {center: [0, 0, 5], size: [4, 4, 8.8]}\n")


# ------------------------------------------------------------ signing key


@pytest.mark.parametrize("mode, warned", [(0o644, True), (0o640, True), (0o600, False)])
def test_a_signing_key_readable_by_others_is_warned(mode: int, warned: bool,
                                                    tmp_path: Path) -> None:
    path = tmp_path / "signed.yaml"
    path.write_text(BASE + f'link:\n  signing_key: "{KEY}"\n')
    os.chmod(path, mode)
    m = load_mission(path)
    expected = (f"link.signing_key: {path} is readable by other users (chmod 600)",)
    assert m.warnings == (expected if warned else ())
    assert KEY not in " ".join(m.warnings)


def test_no_warning_without_a_signing_key(tmp_path: Path) -> None:
    path = tmp_path / "open.yaml"
    path.write_text(BASE)
    os.chmod(path, 0o644)
    assert load_mission(path).warnings == ()


# --------------------------------------------------------------------- docs


def test_every_bound_is_documented() -> None:
    """docs/spec/mission-format.md gives every bound the code holds a mission to."""
    docs = (ROOT / "docs" / "spec" / "mission-format.md").read_text()
    budget_rows = {
        "steps": f"{MAX_STEPS:,}",
        "measurement rate": f"{MAX_MEASUREMENT_RATE_HZ:g} Hz",
        "measurements": f"{MAX_MEASUREMENTS:,}",
        "map cells": f"{MAX_MAP_CELLS:,}",
        "memory": f"{MAX_MEMORY_BYTES // 1024**3} GiB",
        "log": f"{MAX_LOG_BYTES // 1024**3} GiB",
    }
    for name, shown in budget_rows.items():
        assert re.search(rf"^\| {name} \|.*\| {re.escape(shown)} \|", docs, re.M), name
    table = docs[docs.index("### Bounds"):]
    for _, bound, _ in PHYSICAL_BOUNDS:
        shown = f"{bound:,.0f}" if bound >= 10000 else f"{bound:.0f}"
        assert f"| {shown} |" in table, bound
