"""The CLI contract of docs/spec/cli.md, through the installed console script."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import jsonschema
import pytest
from helpers.paths import ROOT, SCHEMAS
from referencing import Registry, Resource

from companion.cli.main import main

MISSIONS = ROOT / "config" / "missions"
PAPER = sorted((MISSIONS / "paper").glob("*.yaml"))
PARNAV = Path(sys.executable).with_name("parnav")


def run(*args: str, check_rc: int | None = 0) -> subprocess.CompletedProcess:
    proc = subprocess.run([str(PARNAV), *args], capture_output=True, text=True, timeout=600)
    if check_rc is not None:
        assert proc.returncode == check_rc, proc.stderr
    return proc


def _validator(name: str) -> jsonschema.Draft202012Validator:
    resources = []
    for p in SCHEMAS.glob("*.schema.json"):
        resources.append((p.name, Resource.from_contents(json.loads(p.read_text()))))
    registry = Registry().with_resources(resources)
    schema = json.loads((SCHEMAS / name).read_text())
    return jsonschema.Draft202012Validator(schema, registry=registry)


@pytest.fixture(scope="module")
def simulate_validator():
    return _validator("simulate.schema.json")


def test_validate_ok_and_json():
    text = run("validate", str(MISSIONS / "demo.yaml")).stdout.splitlines()
    assert text[0] == "ok" and text[1].startswith("budget: 1,800 steps")
    out = json.loads(run("validate", "--json", str(MISSIONS / "demo.yaml")).stdout)
    assert out["ok"] is True and out["budget"]["steps"] == 1800


def test_simulate_json_matches_schema_and_log_and_plot(tmp_path, simulate_validator):
    log, png = tmp_path / "log.csv", tmp_path / "plot.png"
    proc = run("simulate", str(MISSIONS / "demo.yaml"), "--json", "--log", str(log),
               "--plot", str(png))
    out = json.loads(proc.stdout)  # exactly one JSON object on stdout
    simulate_validator.validate(out)
    assert out["mission"] == "demo" and out["law"] == "parallel"
    assert out["sample_time_s"] == 0.05
    v = out["vehicles"][0]
    assert v["intercepted"] is True and v["time_s"] >= v["oracle_time_s"] > 0
    assert v["miss_distance_m"] <= 1.0 and v["collisions"] == 0 and v["min_clearance_m"] is None
    assert "t/oracle" in proc.stderr  # the table went to stderr
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    rows = list(csv.DictReader(log.open()))
    contract = ["t", "vehicle", "x", "y", "z", "vx", "vy", "vz", "target_x", "target_y", "target_z"]
    for col in contract:
        assert col in rows[0]
    # the log lets anyone re-check the result: the last row is within one step of capture
    last = rows[-1]
    d = sum((float(last[f"target_{a}"]) - float(last[a])) ** 2 for a in "xyz") ** 0.5
    assert d < (14 + 8) * 0.05 + 1.0 + 1e-6  # (v_V + v_G) Ts + R
    assert abs(float(last["t"]) - v["time_s"]) <= 0.05


def test_simulate_law_override(simulate_validator):
    out = json.loads(run("simulate", str(MISSIONS / "demo.yaml"), "--law", "ppn", "--json").stdout)
    simulate_validator.validate(out)
    assert out["law"] == "ppn" and out["vehicles"][0]["law"] == "ppn"


def test_compare_json_matches_schema(tmp_path):
    png = tmp_path / "cmp.png"
    proc = run("compare", str(MISSIONS / "paper" / "example3.yaml"), "--laws", "parallel,ppn",
               "--json", "--plot", str(png))
    out = json.loads(proc.stdout)
    _validator("compare.schema.json").validate(out)
    assert set(out["laws"]) == {"parallel", "ppn"}
    assert png.exists()


def test_compare_table_without_json():
    proc = run("compare", str(MISSIONS / "demo.yaml"))
    for law in ("parallel", "ppn", "apn", "pure_pursuit"):
        assert law in proc.stdout
    assert "t/oracle" in proc.stdout


@pytest.mark.parametrize("path", PAPER, ids=[p.stem for p in PAPER])
def test_every_paper_mission_loads_and_runs(path, simulate_validator):
    out = json.loads(run("simulate", str(path), "--json").stdout)
    simulate_validator.validate(out)
    for v in out["vehicles"]:
        assert v["intercepted"], (path.name, v)
        assert v["time_s"] >= v["oracle_time_s"]


BAD_MISSIONS = {
    "missing_required": ("name: x\nvehicles: []\n", "target"),
    "unknown_key": ("name: x\nvehicles:\n  - {name: a, position: [0,0,0], speed: 5, colour: red}\n"
                    "target: {position: [9,9,9], speed: 1}\n", "vehicles[0].colour"),
    "wrong_type": ("name: x\nsample_time: fast\nvehicles:\n  - {name: a, position: [0,0,0], "
                   "speed: 5}\ntarget: {position: [9,9,9], speed: 1}\n", "sample_time"),
    "negative_radius": ("name: x\nvehicles:\n  - {name: a, position: [0,0,0], speed: 5, "
                        "radius: -1}\ntarget: {position: [9,9,9], speed: 1}\n",
                        "vehicles[0].radius"),
    "vmin_ge_vmax": ("name: x\nvehicles:\n  - name: a\n    position: [0,0,0]\n    speed: 5\n"
                     "    limits: {v_min: 6, v_max: 5}\ntarget: {position: [9,9,9], speed: 1}\n",
                     "vehicles[0].limits"),
    "speed_above_vmax": ("name: x\nvehicles:\n  - name: a\n    position: [0,0,0]\n    speed: 9\n"
                         "    limits: {v_max: 5}\ntarget: {position: [9,9,9], speed: 1}\n",
                         "vehicles[0].speed"),
    "bad_expression": ("name: x\nvehicles:\n  - {name: a, position: [0,0,0], speed: 5}\n"
                       "target: {position: [9,9,9], speed: 1, heading: \"__import__('os')\"}\n",
                       "target.heading"),
    "two_shapes": ("name: x\nvehicles:\n  - {name: a, position: [0,0,0], speed: 5}\n"
                   "target: {position: [9,9,9], speed: 1}\nobstacles:\n"
                   "  - {sphere: {center: [1,1,1], radius: 1}, box: {center: [1,1,1], "
                   "size: [1,1,1]}}\n", "obstacles[0]"),
    "dropout_reversed": ("name: x\nvehicles:\n  - {name: a, position: [0,0,0], speed: 5}\n"
                         "target:\n  position: [9,9,9]\n  speed: 1\n  measurement:\n"
                         "    dropouts: [[15.0, 12.0]]\n", "target.measurement.dropouts[0]"),
}


@pytest.mark.parametrize("name", sorted(BAD_MISSIONS))
@pytest.mark.parametrize("command", ["validate", "simulate", "compare"])
def test_invalid_missions_exit_2_naming_the_key(tmp_path, capsys, name, command):
    text, key = BAD_MISSIONS[name]
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    assert main([command, str(path), "--json"]) == 2  # in-process: same code, no start-up cost
    out, err = capsys.readouterr()
    assert out == ""
    assert "Traceback" not in err
    assert key in err and str(path) in err, err
    for line in err.strip().splitlines():  # one line per problem: file:line: key: message
        assert line.startswith(str(path))


def test_invalid_mission_through_the_console_script(tmp_path):
    text, key = BAD_MISSIONS["unknown_key"]
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    proc = run("simulate", str(path), "--json", check_rc=2)
    assert proc.stdout == "" and f"{path}:3: {key}" in proc.stderr, proc.stderr


def test_unreadable_file_and_bad_flag_exit_2(tmp_path):
    proc = run("simulate", str(tmp_path / "nope.yaml"), check_rc=2)
    assert "nope.yaml" in proc.stderr and "Traceback" not in proc.stderr
    proc = run("simulate", str(MISSIONS / "demo.yaml"), "--law", "magic", check_rc=2)
    assert "magic" in proc.stderr
    proc = run("compare", str(MISSIONS / "demo.yaml"), "--laws", "ppn,magic", check_rc=2)
    assert "magic" in proc.stderr


def test_synchronous_arrival_with_one_vehicle_is_independent_arrival(tmp_path):
    """``arrival: synchronous`` is flown (guidance/arrival.py); with one vehicle the
    common time is its own best time, so the engagement is the independent one."""
    path = tmp_path / "sync.yaml"
    path.write_text((MISSIONS / "demo.yaml").read_text() + "arrival: synchronous\n")
    run("validate", str(path))
    sync = json.loads(run("simulate", str(path), "--json").stdout)["vehicles"][0]
    alone = json.loads(run("simulate", str(MISSIONS / "demo.yaml"), "--json").stdout)
    assert sync["intercepted"]
    assert sync["time_s"] == pytest.approx(alone["vehicles"][0]["time_s"], abs=1e-6)


def test_help_for_every_subcommand():
    for sub in ("validate", "simulate", "compare"):
        assert "usage" in run(sub, "--help").stdout


def test_version_prints_the_installed_distribution_version(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out == f"parnav {metadata.version('parnav')}\n"


def test_run_refuses_a_vehicle_name_the_mission_does_not_have():
    proc = run("run", str(MISSIONS / "fleet" / "three_synchronous.yaml"),
               "--vehicle-name", "nobody", "--connect-timeout", "1", check_rc=2)
    assert "nobody" in proc.stderr and "near, mid, far" in proc.stderr
