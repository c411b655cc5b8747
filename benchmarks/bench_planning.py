"""Global-planning benchmark (issue 15): free-space build, intercept planning time, and
Dijkstra + shortening against Lazy Theta*.

Run with ``.venv/bin/python benchmarks/bench_planning.py`` (about 10 minutes on 2 loaded
cores; ``--quick`` for a smoke run). Writes ``benchmarks/results/planning.json`` and
``planning.md``.

World: the city of ``benchmarks/bench_obstacles.py`` (one box, z-cylinder or sphere per
60 m block, 1 m resolution, 0-100 m up), calibrated to about 1e4, 1e5 and 1e6 occupied
cells (:func:`bench_obstacles.calibrated_city`, the same density at every size). R =
1.5 m (vehicle 0.5 m + margin 1 m).

Free space: :meth:`obstacles.free_space.FreeSpace.build` at ``min_cell`` = resolution / 4
(the default: the narrow-gap rule) and = resolution; at 1e6 cells only the latter (the
/4 octree would hold ~5e7 cells: minutes and ~10 GB, over this benchmark's budget).

Engagements: a vehicle at a random free point 2-40 m up, a target 60-150 m away
(horizontal) at a random free point at least 20 m inside the map, flying straight and
level at 5 m/s in a random direction (through buildings too: those samples are not
reachable) and hovering 10 m before the map's side; vehicle speed 20 m/s, horizon 60 s.
Per engagement :meth:`obstacles.planner.PathPlanner.plan_intercept` (a fresh bounded
search each time: the 2 Hz re-plan), timed with ``time.perf_counter``; p50 / p99 over
the engagements. Then :meth:`~obstacles.planner.PathPlanner.plan` to that plan's goal
with ``method`` ``"dijkstra"`` and ``"theta"`` (Lazy Theta*, pure Python), time and
length.

Bounds: each size stops taking engagements after ``--budget`` seconds (and Theta* after
a third of it), so the whole run stays near ten minutes whatever the machine's load.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from bench_obstacles import RADIUS_M, RESOLUTION_M, calibrated_city  # benchmarks/
from machine import machine_info  # benchmarks/machine.py

from obstacles.free_space import FreeSpace
from obstacles.occupancy import map_from_decomposition
from obstacles.planner import PathPlanner

RESULTS_DIR = Path(__file__).resolve().parent / "results"
TARGETS = (10_000, 100_000, 1_000_000)
SPEED_M_S = 20.0
TARGET_SPEED_M_S = 5.0
HORIZON_S = 60.0
GOAL_P99_MS = 50.0  # at 1e5 occupied cells (issue 15)
BIG = 500_000  # above this, only min_cell = resolution


def target_path(b: np.ndarray, v: np.ndarray, bounds: np.ndarray) -> Any:
    """Straight and level from ``b`` at ``v``, hovering once 10 m from the workspace's
    side (the engagement stays on the map)."""
    lo, hi = bounds[0] + 10.0, bounds[1] - 10.0
    with np.errstate(divide="ignore", invalid="ignore"):
        t_side = np.where(v > 0, (hi - b) / v, np.where(v < 0, (lo - b) / v, np.inf))
    t_stop = max(float(np.min(t_side)), 0.0)
    return lambda t: b + v * min(t, t_stop)


def engagements(fs: FreeSpace, bounds: np.ndarray, n: int,
                seed: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(vehicle start, target start, target velocity) with both starts free."""
    rng = np.random.default_rng(seed)
    out: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    for _ in range(50 * n):
        if len(out) == n:
            break
        a = np.array([rng.uniform(bounds[0, 0], bounds[1, 0]),
                      rng.uniform(bounds[0, 1], bounds[1, 1]), rng.uniform(2, 40)])
        ang = rng.uniform(0, 2 * math.pi)
        b = a + rng.uniform(60, 150) * np.array([math.cos(ang), math.sin(ang), 0.0])
        b[2] = rng.uniform(2, 40)
        inside = np.all((b[:2] > bounds[0, :2] + 20) & (b[:2] < bounds[1, :2] - 20))
        if inside and fs.is_free(np.array([a, b])).all():
            heading = rng.uniform(0, 2 * math.pi)
            v = TARGET_SPEED_M_S * np.array([math.cos(heading), math.sin(heading), 0.0])
            out.append((a, b, v))
    return out


def _pct(xs: list[float], q: float) -> float | None:
    return float(np.percentile(xs, q)) if xs else None


def bench_free_space(d: Any, bounds: np.ndarray, u: float, n: int, budget_s: float,
                     seed: int) -> dict[str, Any]:
    fs = FreeSpace.build(d, RADIUS_M, min_cell_m=u)
    occupancy = map_from_decomposition(d)
    row: dict[str, Any] = {"min_cell_m": u, "build_s": fs.build_s, "graph_s": fs.graph_s,
                           "n_cells": fs.n_cells, "n_edges": fs.n_edges}
    planner = PathPlanner(fs, occupancy, RADIUS_M)
    times, cpu, expanded, statuses, lengths = [], [], [], [], []
    goals = []
    t0 = time.perf_counter()
    load0 = os.getloadavg()[0]
    for a, b, v in engagements(fs, bounds, n, seed):
        if time.perf_counter() - t0 > budget_s:
            break
        planner._cache = None  # a fresh search (the vehicle has moved between re-plans)
        t, c = time.perf_counter(), time.process_time()
        plan = planner.plan_intercept(a, SPEED_M_S, target_path(b, v, bounds), 0.0,
                                      HORIZON_S)
        times.append(1e3 * (time.perf_counter() - t))
        cpu.append(1e3 * (time.process_time() - c))
        expanded.append(plan.expanded)
        statuses.append(str(plan.status))
        if plan.ok:
            lengths.append(plan.length_m)
            goals.append((a, plan.goal_m))
    row["intercept"] = {
        "n": len(times), "ms_p50": _pct(times, 50), "ms_p99": _pct(times, 99),
        "ms_max": max(times) if times else None,
        "cpu_ms_p50": _pct(cpu, 50), "cpu_ms_p99": _pct(cpu, 99),
        "load_avg_1min": [load0, os.getloadavg()[0]],
        "expanded_p50": _pct(expanded, 50), "ok": statuses.count("ok"),
        "statuses": {s: statuses.count(s) for s in sorted(set(statuses))}}
    row["methods"] = compare_methods(fs, occupancy, goals, budget_s / 3)
    return row


def compare_methods(fs: FreeSpace, occupancy: Any, goals: list[tuple[np.ndarray, np.ndarray]],
                    budget_s: float) -> dict[str, Any]:
    """plan() to the same goals with Dijkstra + shortening and with Lazy Theta*."""
    planners = {m: PathPlanner(fs, occupancy, RADIUS_M, method=m) for m in ("dijkstra", "theta")}
    res: dict[str, dict[str, list[float]]] = {m: {"ms": [], "len": []} for m in planners}
    t0 = time.perf_counter()
    for a, g in goals:
        if time.perf_counter() - t0 > budget_s:
            break
        pair = {}
        for m, pl in planners.items():
            pl._cache = None
            t = time.perf_counter()
            plan = pl.plan(a, g)
            pair[m] = (1e3 * (time.perf_counter() - t), plan.length_m)
        if all(math.isfinite(p[1]) for p in pair.values()):
            for m, (ms, ln) in pair.items():
                res[m]["ms"].append(ms)
                res[m]["len"].append(ln)
    out: dict[str, Any] = {"n": len(res["dijkstra"]["ms"])}
    for m, r in res.items():
        out[m] = {"ms_p50": _pct(r["ms"], 50), "ms_p99": _pct(r["ms"], 99),
                  "length_m_mean": float(np.mean(r["len"])) if r["len"] else None}
    if out["n"]:
        ratio = np.array(res["theta"]["len"]) / np.array(res["dijkstra"]["len"])
        out["theta_over_dijkstra_length"] = {"median": float(np.median(ratio)),
                                             "min": float(ratio.min()),
                                             "max": float(ratio.max())}
    return out


def _load_note(report: dict[str, Any], machine: dict[str, Any]) -> str:
    """What the measured load says of the wall times (the 1-minute load average per
    size is in the table)."""
    loads = [x for s in report["sizes"] for r in s["free_space"]
             for x in r["intercept"]["load_avg_1min"]]
    peak = max(loads) if loads else 0.0
    if peak > 0.8 * float(machine.get("cpu_count") or 1):
        return (f"**Loaded machine (1-minute load average up to {peak:.1f} on "
                f"{machine.get('cpu_count')} cores): wall times are pessimistic and noisy; "
                "the CPU times (`time.process_time`) leave out the waits for a core.**")
    return (f"1-minute load average at most {peak:.1f} on {machine.get('cpu_count')} cores: "
            "this benchmark had the machine about to itself.")


def render(report: dict[str, Any]) -> str:
    m, c = report["machine"], report["config"]
    lines = ["# Global-planning benchmark (issue 15)", "",
             f"City of `bench_obstacles.py` at {c['resolution_m']:g} m, R = {c['radius_m']:g} m; "
             f"engagements: vehicle {c['speed_m_s']:g} m/s, target {c['target_speed_m_s']:g} m/s "
             f"60-150 m away, horizon {c['horizon_s']:g} s; one fresh `plan_intercept` per "
             "engagement (what a 2 Hz re-plan does).", "",
             f"Machine: {m['platform']}, Python {m['python']}, numpy {m['numpy']}, scipy "
             f"{m['scipy']}, {m['cpu_count']} CPUs, {m['date']}. Wall time "
             f"{report['wall_s']:.0f} s. {_load_note(report, m)}", "",
             "## Free space and intercept planning", "",
             "| occupied cells | min_cell (m) | free cells | edges | build (s) | graph (s) | "
             "engagements | plan_intercept p50 (ms) | p99 (ms) | max (ms) | CPU p50 / p99 (ms) |"
             " cells settled p50 | OK | load avg |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in report["sizes"]:
        for r in s["free_space"]:
            i = r["intercept"]
            lines.append(
                f"| {s['n_occupied']} | {r['min_cell_m']:g} | {r['n_cells']} | {r['n_edges']} | "
                f"{r['build_s']:.1f} | {r['graph_s']:.1f} | {i['n']} | {_f(i['ms_p50'])} | "
                f"{_f(i['ms_p99'])} | {_f(i['ms_max'])} | {_f(i['cpu_ms_p50'])} / "
                f"{_f(i['cpu_ms_p99'])} | {_f(i['expanded_p50'], '.0f')} | {i['ok']}/{i['n']} | "
                f"{i['load_avg_1min'][0]:.1f}-{i['load_avg_1min'][1]:.1f} |")
    g = report["goal"]
    lines += ["", f"Goal: p99 <= {GOAL_P99_MS:g} ms at 1e5 occupied cells. "
              + "; ".join(f"min_cell {k}: p99 {_f(v['ms_p99'])} ms, "
                          f"{'met' if v['met'] else 'missed'}" for k, v in g.items()), "",
              "## Dijkstra + shortening vs Lazy Theta* (plan() to the intercept goals)", "",
              "| occupied cells | min_cell (m) | pairs | Dijkstra p50 / p99 (ms) | "
              "Theta* p50 / p99 (ms) | Theta* / Dijkstra length median (min-max) |",
              "|---|---|---|---|---|---|"]
    for s in report["sizes"]:
        for r in s["free_space"]:
            mm = r["methods"]
            ratio = mm.get("theta_over_dijkstra_length")
            rt = "-" if ratio is None else (f"{ratio['median']:.3f} ({ratio['min']:.3f}-"
                                            f"{ratio['max']:.3f})")
            lines.append(
                f"| {s['n_occupied']} | {r['min_cell_m']:g} | {mm['n']} | "
                f"{_f(mm['dijkstra']['ms_p50'])} / {_f(mm['dijkstra']['ms_p99'])} | "
                f"{_f(mm['theta']['ms_p50'])} / {_f(mm['theta']['ms_p99'])} | {rt} |")
    lines += ["", "Lazy Theta* is pure Python (heapq + one FCL capsule per expansion); "
              "Dijkstra is scipy's C implementation bounded by a distance limit, then the "
              "greedy shortening with the same FCL check.", ""]
    return "\n".join(lines)


def _f(x: Any, spec: str = ".1f") -> str:
    return "-" if x is None else format(x, spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--engagements", type=int, default=200)
    ap.add_argument("--budget", type=float, default=45.0,
                    help="seconds of engagements per size and min_cell")
    ap.add_argument("--sizes", type=str, default=",".join(str(t) for t in TARGETS))
    ap.add_argument("--quick", action="store_true", help="small smoke run")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--out", type=Path, default=RESULTS_DIR)
    args = ap.parse_args(argv)
    targets = [int(float(s)) for s in args.sizes.split(",")]
    if args.quick:
        targets, args.engagements, args.budget = targets[:1], 20, 10.0
    t_start = time.perf_counter()
    sizes = []
    for target in targets:
        _, bounds, d = calibrated_city(target)
        row: dict[str, Any] = {"target": target, "n_occupied": d.n_occupied,
                               "workspace_m": (bounds[1] - bounds[0]).tolist(),
                               "free_space": []}
        cells = [RESOLUTION_M] if target > BIG else [RESOLUTION_M / 4, RESOLUTION_M]
        for u in cells:
            r = bench_free_space(d, bounds, u, args.engagements, args.budget, args.seed)
            row["free_space"].append(r)
            i = r["intercept"]
            print(f"{d.n_occupied:>8} occupied, min_cell {u:g}: {r['n_cells']} cells, build "
                  f"{r['build_s']:.1f} s, intercept p50 {_f(i['ms_p50'])} ms p99 "
                  f"{_f(i['ms_p99'])} ms ({time.perf_counter() - t_start:.0f} s)",
                  file=sys.stderr)
        sizes.append(row)
    goal = {}
    for s in sizes:
        if s["target"] == 100_000:
            for r in s["free_space"]:
                p99 = r["intercept"]["ms_p99"]
                goal[f"{r['min_cell_m']:g} m"] = {"ms_p99": p99,
                                                  "met": p99 is not None and p99 <= GOAL_P99_MS}
    report: dict[str, Any] = {
        "suite": "planning",
        "machine": machine_info("scipy", "python-fcl"),
        "config": {"resolution_m": RESOLUTION_M, "radius_m": RADIUS_M, "speed_m_s": SPEED_M_S,
                   "target_speed_m_s": TARGET_SPEED_M_S, "horizon_s": HORIZON_S,
                   "engagements": args.engagements, "budget_s": args.budget,
                   "targets": targets, "seed": args.seed},
        "sizes": sizes, "goal": goal,
        "wall_s": time.perf_counter() - t_start,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "planning.json").write_text(json.dumps(report, indent=2, allow_nan=False)
                                            + "\n")
    md = render(report)
    (args.out / "planning.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
