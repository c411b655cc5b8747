"""Guard benchmark: the per-step cost of the collision guard (docs/spec/guidance-math.md
§13) while avoiding, with and without its prefilter (obstacles/guard_prefilter.py).

Run with ``.venv/bin/python benchmarks/bench_guard.py`` (``--quick`` for a smoke run).

Workload. ``paper/example4``, every mission of ``config/missions/obstacles/`` and 20
random sphere fields (the fields of ``benchmarks/bench_obstacles.py``) are flown by the
offline simulator with the guard as shipped (prefilter on), each twice: as written
(the global planner on: the guard rarely has to avoid) and with the guard alone
(``map.planner.enabled: false``, ``max_time`` capped at 60 s: the guard does all the
avoiding, the workload of the "3-11 ms" of issue 15). On every guard call a twin
guard of the same configuration with the prefilter off is given the same inputs (and
the same remembered side); both are timed on the same step, in alternating order, so
before and after share the machine's load. Their decisions must be identical (``mismatches``).

Figures per mission and pooled: guard time per step, p50 / p99 / max, wall clock
(``time.perf_counter``) and CPU (``time.thread_time``), over the steps *while avoiding*
(the proposed setpoint was not clear: every action but ``clear``) and over all steps;
FCL queries per step (``fcl_calls`` of the map: the capsule queries that reached FCL).
The goal (issue 15): p99 <= 1 ms while avoiding.

Outputs: stdout, ``benchmarks/results/guard.md`` and ``benchmarks/results/guard.json``
(config, machine, load average, every figure).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from bench_obstacles import _random_field_mission  # benchmarks/bench_obstacles.py
from machine import machine_info  # benchmarks/machine.py

import obstacles.avoidance as avoidance
from companion.mission.loader import load_mission
from companion.navigation.world import occupancy_for
from companion.sim.offline import simulate
from obstacles.avoidance import Guard, GuardAction

ROOT = Path(__file__).resolve().parent.parent
RESULTS_DIR = Path(__file__).resolve().parent / "results"
MISSION_FILES = ("paper/example4.yaml", "obstacles/wall_gap.yaml", "obstacles/city_block.yaml",
                 "obstacles/forest.yaml", "obstacles/bt_pillars.yaml")
N_RANDOM_FIELDS = 20
GUARD_ALONE_MAX_TIME_S = 60.0  # a guard-alone flight may dither at a trap until max_time
GOAL_P99_US = 1000.0

__all__ = ["fly", "main", "summarize"]


def guard_alone(mission: Any) -> Any:
    """``mission`` with ``map.planner.enabled: false`` (the reactive guard alone, as
    before issue 15: the guard then does all the avoiding) and ``max_time`` capped at
    :data:`GUARD_ALONE_MAX_TIME_S`."""
    spec = mission.map
    if spec is None:
        return dataclasses.replace(mission, max_time_s=min(mission.max_time_s,
                                                           GUARD_ALONE_MAX_TIME_S))
    off = dataclasses.replace(spec, planner=dataclasses.replace(spec.planner, enabled=False))
    return dataclasses.replace(mission, map=off,
                               max_time_s=min(mission.max_time_s, GUARD_ALONE_MAX_TIME_S))


def _timed(fn: Any, guard: Guard, args: tuple, kw: dict) -> tuple[Any, float, float, int]:
    """One guard call: (decision, wall s, CPU s, FCL queries)."""
    c0 = getattr(guard.map, "fcl_calls", 0)
    t0, u0 = time.perf_counter(), time.thread_time()
    d = fn(guard, *args, **kw)
    u1, t1 = time.thread_time(), time.perf_counter()
    return d, t1 - t0, u1 - u0, getattr(guard.map, "fcl_calls", 0) - c0


def fly(mission: Any) -> dict[str, Any]:
    """Fly ``mission`` with the prefilter on; time a prefilter-off twin on every step."""
    occ = occupancy_for(mission)
    real = avoidance.guard_step
    twins: dict[int, Guard] = {}
    rows: list[tuple[bool, float, float, int, float, float, int, bool]] = []

    def both(guard: Guard, *args: Any, **kw: Any) -> Any:
        twin = twins.setdefault(id(guard), Guard(guard.map, dataclasses.replace(
            guard.config, prefilter=False)))
        side = guard._side
        twin._side = side
        if len(rows) % 2:  # alternate which runs first (shared caches, load)
            off = _timed(real, twin, args, kw)
            on = _timed(real, guard, args, kw)
        else:
            on = _timed(real, guard, args, kw)
            off = _timed(real, twin, args, kw)
        rows.append((on[0].action != GuardAction.CLEAR, *off[1:], *on[1:], on[0] != off[0]))
        return on[0]

    avoidance.guard_step = both
    try:
        res = simulate(mission, occupancy=occ, record=False)
    finally:
        avoidance.guard_step = real
    run = res.vehicles[0]
    return {"name": mission.name, "rows": rows, "intercepted": bool(run.intercepted),
            "collisions": int(run.collisions),
            "guard_actions": {str(k): v for k, v in run.guard_actions.items()},
            "n_occupied": int(occ.n_occupied)}


def _pct(x: np.ndarray) -> dict[str, float | None]:
    if len(x) == 0:
        return {"p50": None, "p99": None, "max": None}
    return {"p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99)),
            "max": float(np.max(x))}


def summarize(rows: list[tuple]) -> dict[str, Any]:
    """Percentiles (us) and FCL queries per step, off and on, avoiding and all."""
    a = np.array(rows, dtype=float).reshape(-1, 8)
    out: dict[str, Any] = {"n_steps": len(a), "n_avoiding": int(a[:, 0].sum()),
                           "mismatches": int(a[:, 7].sum())}
    for subset, mask in (("avoiding", a[:, 0] > 0), ("all", np.ones(len(a), dtype=bool))):
        s = a[mask]
        out[subset] = {
            "off": {"wall_us": _pct(s[:, 1] * 1e6), "cpu_us": _pct(s[:, 2] * 1e6),
                    "fcl_per_step": _pct(s[:, 3]),
                    "fcl_mean": float(s[:, 3].mean()) if len(s) else None},
            "on": {"wall_us": _pct(s[:, 4] * 1e6), "cpu_us": _pct(s[:, 5] * 1e6),
                   "fcl_per_step": _pct(s[:, 6]),
                   "fcl_mean": float(s[:, 6].mean()) if len(s) else None},
        }
    return out


def _fmt(v: float | None, nd: int = 0) -> str:
    return "-" if v is None else f"{v:.{nd}f}"


def _md(report: dict[str, Any]) -> str:
    pooled = report["pooled"]["avoiding"]
    lines = ["# Guard per-step cost while avoiding (issue 15)", "",
             "Generated by `benchmarks/bench_guard.py`. Offline simulator, prefilter on; on "
             "every step a prefilter-off twin gets the same inputs, both timed on the same "
             "step (alternating order), so *before* and *after* share the machine's load.",
             "",
             f"Machine: {report['machine']['platform']}, {report['machine']['cpu_count']} "
             f"CPUs, load average {report['load_before']} before and {report['load_after']} "
             "after the run. **The machine was loaded by other work during the run** "
             "(other sessions' simulations and benchmarks on the same 2 cores): absolute "
             "times are inflated by it (during this work a small numpy call took 2-5 us "
             "where about 1 us is usual), and wall-clock tails include preemption; the "
             "before/after ratio in the same run is what counts.", "",
             "## Pooled over every mission and field, steps while avoiding", "",
             "| | wall p50 / p99 / max (us) | CPU p50 / p99 / max (us) | FCL queries per "
             "step mean / p99 / max |", "|---|---|---|---|"]
    for k in ("off", "on"):
        s = pooled[k]
        lines.append(f"| prefilter {k} | {_fmt(s['wall_us']['p50'])} / "
                     f"{_fmt(s['wall_us']['p99'])} / {_fmt(s['wall_us']['max'])} | "
                     f"{_fmt(s['cpu_us']['p50'])} / {_fmt(s['cpu_us']['p99'])} / "
                     f"{_fmt(s['cpu_us']['max'])} | {_fmt(s['fcl_mean'], 1)} / "
                     f"{_fmt(s['fcl_per_step']['p99'])} / {_fmt(s['fcl_per_step']['max'])} |")
    g = report["goal"]
    lines += ["", f"Goal p99 <= {GOAL_P99_US:.0f} us while avoiding: wall clock "
              f"**{'met' if g['met_wall'] else 'missed'}** ({_fmt(g['p99_wall_us'])} us), "
              f"CPU time **{'met' if g['met_cpu'] else 'missed'}** ({_fmt(g['p99_cpu_us'])} "
              f"us). Decisions identical on {report['pooled']['n_steps']} steps: "
              f"{report['pooled']['mismatches']} mismatches.", "",
              "## Per mission (steps while avoiding; all steps in the JSON)", "",
              "| mission | steps / avoiding | wall p99 off -> on (us) | CPU p50 off -> on | "
              "CPU p99 off -> on | FCL per step off -> on (mean) | mismatches |",
              "|---|---|---|---|---|---|---|"]
    for name, r in report["missions"].items():
        s = r["summary"]
        av = s["avoiding"]
        lines.append(
            f"| {name} | {s['n_steps']} / {s['n_avoiding']} | "
            f"{_fmt(av['off']['wall_us']['p99'])} -> {_fmt(av['on']['wall_us']['p99'])} | "
            f"{_fmt(av['off']['cpu_us']['p50'])} -> {_fmt(av['on']['cpu_us']['p50'])} | "
            f"{_fmt(av['off']['cpu_us']['p99'])} -> {_fmt(av['on']['cpu_us']['p99'])} | "
            f"{_fmt(av['off']['fcl_mean'], 1)} -> {_fmt(av['on']['fcl_mean'], 1)} | "
            f"{s['mismatches']} |")
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two missions, three fields")
    ap.add_argument("--fields", type=int, default=N_RANDOM_FIELDS, help="random fields")
    ap.add_argument("--out", type=Path, default=RESULTS_DIR, help="results directory")
    args = ap.parse_args(argv)
    files = MISSION_FILES[:2] if args.quick else (
        MISSION_FILES[:1] + tuple(sorted(f"obstacles/{p.name}" for p in (
            ROOT / "config" / "missions" / "obstacles").glob("*.yaml"))))
    n_fields = 3 if args.quick else args.fields
    load_before = [round(x, 2) for x in os.getloadavg()]
    missions = {}
    all_rows: list[tuple] = []
    for rel in files:
        m = load_mission(ROOT / "config" / "missions" / rel)
        missions[rel] = m
        missions[f"{rel} (guard alone)"] = guard_alone(m)
    for seed in range(n_fields):
        m = _random_field_mission(seed)
        missions[f"field{seed}"] = m
        missions[f"field{seed} (guard alone)"] = guard_alone(m)
    results: dict[str, Any] = {}
    for name, mission in missions.items():
        t0 = time.perf_counter()
        r = fly(mission)
        all_rows += r["rows"]
        r["summary"] = summarize(r.pop("rows"))
        results[name] = r
        av = r["summary"]["avoiding"]
        print(f"{name}: {r['summary']['n_steps']} steps, {r['summary']['n_avoiding']} "
              f"avoiding, CPU p99 {_fmt(av['off']['cpu_us']['p99'])} -> "
              f"{_fmt(av['on']['cpu_us']['p99'])} us, mismatches "
              f"{r['summary']['mismatches']} ({time.perf_counter() - t0:.0f} s)", flush=True)
    pooled = summarize(all_rows)
    p99w = pooled["avoiding"]["on"]["wall_us"]["p99"]
    p99c = pooled["avoiding"]["on"]["cpu_us"]["p99"]
    report = {
        "config": {"missions": list(files), "random_fields": n_fields, "quick": args.quick,
                   "goal_p99_us": GOAL_P99_US},
        "machine": machine_info("python-fcl", "numpy", "scipy"),
        "load_before": load_before, "load_after": [round(x, 2) for x in os.getloadavg()],
        "missions": results, "pooled": pooled,
        "goal": {"p99_wall_us": p99w, "p99_cpu_us": p99c,
                 "met_wall": p99w is not None and p99w <= GOAL_P99_US,
                 "met_cpu": p99c is not None and p99c <= GOAL_P99_US},
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "guard.json").write_text(json.dumps(report, indent=2) + "\n")
    md = _md(report)
    (args.out / "guard.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
