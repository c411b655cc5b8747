"""benchmarks/report.py: the full report in docs/benchmarks.md and the README's headline
table, each the generated block between the markers of its file.

Generation runs on a temporary copy of benchmarks/results, a temporary README and a
temporary page, so these tests do not depend on the working tree's files being in sync;
the last test checks exactly that (a stale README or page fails ``make test``).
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

# loaded from its file: a benchmark helper, not a package on the test path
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
    """A copy of the results files, a README and a docs page with an empty (stale) block."""
    results = tmp_path / "results"
    results.mkdir()
    for p in RESULTS.glob("*.json"):
        shutil.copy(p, results / p.name)
    readme = tmp_path / "README.md"
    for path in (readme, page_of(results)):
        path.write_text(f"{PROSE_BEFORE}{report.BEGIN}\nold hand-written table\n"
                        f"{report.END}{PROSE_AFTER}")
    return results, readme


def page_of(results: Path) -> Path:
    """The temporary docs/benchmarks.md of a test (beside its results)."""
    return results.parent / "benchmarks.md"


def generate(results: Path, readme: Path, *extra: str) -> int:
    return report.main(["--results", str(results), "--readme", str(readme),
                        "--page", str(page_of(results)), *extra])


def block(path: Path) -> str:
    text = path.read_text()
    return text.split(report.BEGIN)[1].split(report.END)[0]


def test_results_directory_is_not_empty():
    assert sorted(p.name for p in RESULTS.glob("*.json")), "no benchmarks/results/*.json"


def test_every_suite_appears_with_its_machine_and_goals(env):
    results, readme = env
    assert generate(results, readme) == 0
    rep = block(page_of(results))
    head = block(readme)
    assert "old hand-written table" not in rep
    assert "old hand-written table" not in head
    for path in sorted(results.glob("*.json")):
        data = json.loads(path.read_text())
        assert (data.get("machine") or {}).get("date"), (
            f"{path.name} has no machine block (benchmarks/machine.py machine_info())")
        assert f"(`{path.name}`)" in rep, path.name  # its section heading
        date = data["machine"]["date"][:10]
        assert f"Ran {date}" in rep, path.name  # the machine line, with its date
        row = next(line for line in head.splitlines() if line.startswith(f"| {path.stem} |"))
        assert row.endswith(f"| {date} |"), path.name  # its headline row, with its date
    assert "| goal | measured in the same run | verdict |" in rep
    assert "](docs/benchmarks.md)" in head  # the README links the full report


def test_headline_figures_come_from_the_results(env):
    results, readme = env
    assert generate(results, readme) == 0
    blk = block(page_of(results))
    head = block(readme)
    g = json.loads((results / "guidance.json").read_text())
    allrow = g["aggregates"]["all"]
    for law in ("parallel", "ppn"):
        assert f"{allrow[law]['ratio_median']:.4f}" in blk
        assert f"{allrow[law]['ratio_median']:.4f}" in head
    assert f"worst {g['cv_check']['max_ratio']:.4f}" in blk
    assert f"worst {g['cv_check']['max_ratio']:.4f}" in head
    o = json.loads((results / "obstacles.json").read_text())
    size = o["sizes"][-1]["structures"]
    octree = size["fcl_octree"]["fast_path"]["near"]["us"]
    brute = size["brute_force"]["near"]["us"]
    assert f"| {brute / octree:.0f}x |" in blk  # brute force / OcTree, same run
    assert f"({brute / octree:.0f}x slower)" in head
    c = json.loads((results / "companion_loop.json").read_text())
    for run in c["runs"]:
        assert f"{100 * run['rate_hz'] / run['rate_target_hz']:.1f}%" in blk
    run = next(r for r in c["runs"] if r["backend"] == "pymavlink" and r["rate_target_hz"] == 100)
    assert f"| {100 * run['rate_hz'] / run['rate_target_hz']:.1f}%, p99 " in head


def test_block_is_replaced_idempotently(env):
    results, readme = env
    page = page_of(results)
    assert generate(results, readme) == 0
    first_readme = readme.read_text()
    first_report = page.read_text()
    assert generate(results, readme) == 0
    assert readme.read_text() == first_readme
    assert page.read_text() == first_report
    for first in (first_readme, first_report):
        assert first.startswith(PROSE_BEFORE + report.BEGIN + "\n")
        assert first.endswith(report.END + PROSE_AFTER)
        assert first.count(report.BEGIN) == first.count(report.END) == 1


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
    page = page_of(results)
    assert generate(results, readme) == 0
    good = page.read_text()
    page.write_text(good.replace("| guidance", "| tampered", 1).replace(
        "**met**", "**MISSED**", 1))
    assert page.read_text() != good
    assert generate(results, readme, "--check") == 1
    page.write_text(good + "\nprose appended outside the block\n")
    assert generate(results, readme, "--check") == 0  # only the block is generated
    page.write_text("edited by hand, markers gone\n")
    assert generate(results, readme, "--check") == 2


def test_check_command_line_exit_status(env):
    results, readme = env
    cmd = [sys.executable, str(SCRIPT), "--results", str(results), "--readme", str(readme),
           "--page", str(page_of(results))]
    assert subprocess.run([*cmd, "--check"], capture_output=True).returncode == 1
    assert subprocess.run(cmd, capture_output=True).returncode == 0
    done = subprocess.run([*cmd, "--check"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_missing_markers_is_an_error(env):
    results, readme = env
    readme.write_text("no markers here\n")
    assert generate(results, readme) == 2
    assert readme.read_text() == "no markers here\n"
    assert "old hand-written table" in page_of(results).read_text()  # nothing written


def test_unknown_suite_appears(env):
    results, readme = env
    (results / "zz_new_suite.json").write_text(json.dumps({
        "suite": "zz_new_suite", "machine": MACHINE, "wall_s": 12.0, "answer": 42.5,
        "rows": [{"name": "first-row", "ratio": 1.25}, {"name": "second-row", "ratio": 2.5}],
        "goals": {"spread": {"target_s": 1.0, "measured_s": 2.4, "met": False}},
    }))
    assert generate(results, readme) == 0
    text = block(page_of(results))
    assert "(`zz_new_suite.json`)" in text
    assert "first-row" in text and "second-row" in text
    assert "| answer | 42.5 |" in text
    assert "| spread | target_s 1, measured_s 2.4 | **MISSED** |" in text
    assert "2026-12-14 17:00 UTC on Linux-test" in text
    row = next(line for line in block(readme).splitlines() if "| zz_new_suite |" in line)
    assert "| 0 of 1 met, **1 missed** | 2026-12-14 |" in row


def test_unreadable_results_file_still_appears(env):
    results, readme = env
    (results / "broken.json").write_text("{not json")
    assert generate(results, readme) == 0
    assert "(`broken.json`)" in block(page_of(results))
    assert "Could not be read" in block(page_of(results))
    assert "| broken | no headline figure |" in block(readme)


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
    blk = block(page_of(results))
    head_rows = [line for line in blk.splitlines() if "| headline |" in line]
    assert len(head_rows) == 3  # one headline per mission
    wall_row = next(r for r in head_rows if "wall_gap" in r)
    assert "| 90% | 1.234 | 1.200 | 1.057 |" in wall_row  # against the no-fault cell
    assert wall_row.rstrip().endswith("| 0 | 0 | 17 |")  # into occupied, contacts, trapped
    assert "headline faults, on every mission | 97% over 60 runs" in blk
    assert "| 97% of 60 runs, 1.234 |" in block(readme)  # the README's headline row
    assert "worst obstacles/wall_gap 90% | **MISSED** |" in blk
    assert "no setpoint into an occupied cell, whole matrix | 9 | **MISSED** |" in blk
    rep = blk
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
    blk = block(page_of(results))
    row = next(line for line in blk.splitlines() if "| headline |" in line)
    assert row == "| demo | headline | 20 | 100% | 1.112 | 1.133 | - | 0 | - | 0 | - | 7 |"
    assert "no setpoint into an occupied cell, whole matrix | not recorded" in blk


def test_repository_readme_is_in_sync_with_the_results():
    done = subprocess.run([sys.executable, str(SCRIPT), "--check"], capture_output=True,
                          text=True, cwd=ROOT)
    assert done.returncode == 0, (
        "README.md's or docs/benchmarks.md's benchmark block is stale: run "
        "`.venv/bin/python benchmarks/report.py`\n" + done.stderr)
