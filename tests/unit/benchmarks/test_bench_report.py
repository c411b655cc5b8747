"""benchmarks/report.py: the benchmark report and the README's generated block.

Generation runs on a temporary copy of benchmarks/results and a temporary README, so
these tests do not depend on the working tree's README being in sync; the last test
checks exactly that (a stale README fails ``make test``).
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from helpers.paths import ROOT

RESULTS = ROOT / "benchmarks" / "results"
SCRIPT = ROOT / "benchmarks" / "report.py"

# loaded from its file: benchmarks/ must not go on sys.path (benchmarks/estimation.py
# would shadow the estimation package)
_spec = importlib.util.spec_from_file_location("bench_report", SCRIPT)
report = importlib.util.module_from_spec(_spec)
sys.modules["bench_report"] = report
_spec.loader.exec_module(report)

PROSE_BEFORE = "# project\n\nHand-written prose before the block.\n\n"
PROSE_AFTER = "\n\nNotes after the block, kept as they are.\n"
MACHINE = {"platform": "Linux-test", "python": "3.11.7", "cpu_count": 2,
           "date": "2026-12-14T17:00:00+00:00"}


@pytest.fixture
def env(tmp_path: Path) -> tuple[Path, Path]:
    """A copy of the results files and a README with an empty (stale) block."""
    results = tmp_path / "results"
    results.mkdir()
    for p in RESULTS.glob("*.json"):
        shutil.copy(p, results / p.name)
    readme = tmp_path / "README.md"
    readme.write_text(f"{PROSE_BEFORE}{report.BEGIN}\nold hand-written table\n"
                      f"{report.END}{PROSE_AFTER}")
    return results, readme


def generate(results: Path, readme: Path, *extra: str) -> int:
    return report.main(["--results", str(results), "--readme", str(readme), *extra])


def block(readme: Path) -> str:
    text = readme.read_text()
    return text.split(report.BEGIN)[1].split(report.END)[0]


def test_results_directory_is_not_empty():
    assert sorted(p.name for p in RESULTS.glob("*.json")), "no benchmarks/results/*.json"


def test_every_suite_appears_with_its_machine_and_goals(env):
    results, readme = env
    assert generate(results, readme) == 0
    rep = (results / "REPORT.md").read_text()
    blk = block(readme)
    assert "old hand-written table" not in blk
    for path in sorted(results.glob("*.json")):
        data = json.loads(path.read_text())
        assert (data.get("machine") or {}).get("date"), (
            f"{path.name} has no machine block (benchmarks/machine.py machine_info())")
        for text in (rep, blk):
            assert f"(`{path.name}`)" in text, path.name  # its section heading
            date = data["machine"]["date"][:10]
            assert f"Ran {date}" in text, path.name  # the machine line, with its date
    assert "| goal | measured in the same run | verdict |" in blk


def test_headline_figures_come_from_the_results(env):
    results, readme = env
    assert generate(results, readme) == 0
    blk = block(readme)
    g = json.loads((results / "guidance.json").read_text())
    allrow = g["aggregates"]["all"]
    for law in ("parallel", "ppn"):
        assert f"{allrow[law]['ratio_median']:.4f}" in blk
    assert f"worst {g['cv_check']['max_ratio']:.4f}" in blk
    o = json.loads((results / "obstacles.json").read_text())
    size = o["sizes"][-1]["structures"]
    octree = size["fcl_octree"]["fast_path"]["near"]["us"]
    brute = size["brute_force"]["near"]["us"]
    assert f"| {brute / octree:.0f}x |" in blk  # brute force / OcTree, same run
    c = json.loads((results / "companion_loop.json").read_text())
    for run in c["runs"]:
        assert f"{100 * run['rate_hz'] / run['rate_target_hz']:.1f}%" in blk


def test_block_is_replaced_idempotently(env):
    results, readme = env
    assert generate(results, readme) == 0
    first_readme = readme.read_text()
    first_report = (results / "REPORT.md").read_text()
    assert generate(results, readme) == 0
    assert readme.read_text() == first_readme
    assert (results / "REPORT.md").read_text() == first_report
    assert first_readme.startswith(PROSE_BEFORE + report.BEGIN + "\n")
    assert first_readme.endswith(report.END + PROSE_AFTER)
    assert first_readme.count(report.BEGIN) == first_readme.count(report.END) == 1


def test_check_fails_on_a_tampered_readme_and_passes_once_regenerated(env):
    results, readme = env
    assert generate(results, readme, "--check") == 1  # the stale fixture block
    assert "old hand-written table" in readme.read_text()  # --check writes nothing
    assert generate(results, readme) == 0
    assert generate(results, readme, "--check") == 0
    good = readme.read_text()
    readme.write_text(good.replace("| guidance", "| tampered", 1).replace(
        "**met**", "**MISSED**", 1))
    assert readme.read_text() != good
    assert generate(results, readme, "--check") == 1
    readme.write_text(good + "\nprose appended outside the block\n")
    assert generate(results, readme, "--check") == 0  # only the block is generated
    assert generate(results, readme) == 0
    assert generate(results, readme, "--check") == 0


def test_check_fails_on_a_stale_report(env):
    results, readme = env
    assert generate(results, readme) == 0
    (results / "REPORT.md").write_text("edited by hand\n")
    assert generate(results, readme, "--check") == 1


def test_check_command_line_exit_status(env):
    results, readme = env
    cmd = [sys.executable, str(SCRIPT), "--results", str(results), "--readme", str(readme)]
    assert subprocess.run([*cmd, "--check"], capture_output=True).returncode == 1
    assert subprocess.run(cmd, capture_output=True).returncode == 0
    done = subprocess.run([*cmd, "--check"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_missing_markers_is_an_error(env):
    results, readme = env
    readme.write_text("no markers here\n")
    assert generate(results, readme) == 2
    assert readme.read_text() == "no markers here\n"


def test_unknown_suite_appears(env):
    results, readme = env
    (results / "zz_new_suite.json").write_text(json.dumps({
        "suite": "zz_new_suite", "machine": MACHINE, "wall_s": 12.0, "answer": 42.5,
        "rows": [{"name": "first-row", "ratio": 1.25}, {"name": "second-row", "ratio": 2.5}],
        "goals": {"spread": {"target_s": 1.0, "measured_s": 2.4, "met": False}},
    }))
    assert generate(results, readme) == 0
    for text in ((results / "REPORT.md").read_text(), block(readme)):
        assert "(`zz_new_suite.json`)" in text
        assert "first-row" in text and "second-row" in text
        assert "| answer | 42.5 |" in text
        assert "| spread | target_s 1, measured_s 2.4 | **MISSED** |" in text
        assert "2026-12-14 17:00 UTC on Linux-test" in text


def test_unreadable_results_file_still_appears(env):
    results, readme = env
    (results / "broken.json").write_text("{not json")
    assert generate(results, readme) == 0
    assert "(`broken.json`)" in block(readme)
    assert "Could not be read" in block(readme)


def _fault_cell(cell: str, mission: str, **kw) -> dict:
    row = {"cell": cell, "mission": mission, "runs": 2, "intercept_rate": 1.0,
           "t_over_oracle_median": 1.1, "t_over_oracle_p90": 1.2, "failsafes": 0,
           "failsafe_kinds": [], "setpoints_into_occupied": 0, "contacts": 0, "trapped": 0,
           "outcomes": ["intercepted"]}
    return {**row, **kw}


def test_faults_per_mission_headline_cells(env):
    results, readme = env
    missions = ("demo.yaml", "obstacles/wall_gap.yaml", "noisy/demo_noisy.yaml")
    cells = []
    for m in missions:
        wall = "wall" in m
        cells.append(_fault_cell("headline", m, runs=20, intercept_rate=0.9 if wall else 1.0,
                                 trapped=17 if wall else 0, t_over_oracle_median=1.234))
        cells.append(_fault_cell("loss 0%, latency 0 ms", m, t_over_oracle_median=1.0567))
        cells.append(_fault_cell("loss 50%, latency 300 ms", m, intercept_rate=0.5))
        cells.append(_fault_cell("headline + dropout 5 s", m, failsafes=2,
                                 failsafe_kinds=["target_lost"], setpoints_into_occupied=3))
    (results / "faults.json").write_text(json.dumps(
        {"suite": "faults", "machine": MACHINE, "workers": 6, "wall_s": 1800.0,
         "cells": cells, "runs": []}))
    assert generate(results, readme) == 0
    blk = block(readme)
    head_rows = [line for line in blk.splitlines() if "| headline |" in line]
    assert len(head_rows) == 3  # one headline per mission
    wall_row = next(r for r in head_rows if "wall_gap" in r)
    assert "| 90% | 1.234 | 1.200 | 1.057 |" in wall_row  # against the no-fault cell
    assert wall_row.rstrip().endswith("| 0 | 0 | 17 |")  # into occupied, contacts, trapped
    assert "headline faults, on every mission | 97% over 60 runs" in blk
    assert "worst obstacles/wall_gap 90% | **MISSED** |" in blk
    assert "no setpoint into an occupied cell, whole matrix | 9 | **MISSED** |" in blk
    rep = (results / "REPORT.md").read_text()
    assert "obstacles/wall_gap: intercepts · t / t* median" in rep  # the loss x latency grid
    assert "| 30% | - | 90% · 1.234 |" in rep  # the headline is the grid's 30 % / 200 ms


def test_faults_old_layout_shows_missing_keys_as_dash(env):
    results, readme = env
    old = {"cell": "headline", "mission": "demo.yaml", "runs": 20, "intercept_rate": 1.0,
           "t_over_oracle_median": 1.112, "t_over_oracle_p90": 1.133, "failsafes": 0,
           "failsafe_kinds": [], "unsafe_setpoints": 7, "contacts": 0,
           "outcomes": ["intercepted"]}
    (results / "faults.json").write_text(json.dumps(
        {"suite": "faults", "machine": MACHINE, "workers": 2, "wall_s": 977.0,
         "cells": [old], "runs": []}))
    assert generate(results, readme) == 0
    blk = block(readme)
    row = next(line for line in blk.splitlines() if "| headline |" in line)
    assert row == "| demo | headline | 20 | 100% | 1.112 | 1.133 | - | 0 | - | 0 | - | 7 |"
    assert "no setpoint into an occupied cell, whole matrix | not recorded" in blk


def test_repository_readme_is_in_sync_with_the_results():
    done = subprocess.run([sys.executable, str(SCRIPT), "--check"], capture_output=True,
                          text=True, cwd=ROOT)
    assert done.returncode == 0, (
        "README.md's benchmark block or benchmarks/results/REPORT.md is stale: run "
        "`.venv/bin/python benchmarks/report.py`\n" + done.stderr)
