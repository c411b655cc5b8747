"""Fault matrix: the companion against the SITL harness over loopback UDP under link
faults (loss, latency, jitter, duplication, corruption) and target dropouts.

Each engagement is a real ``demo_engagement`` (harness + companion in one event loop,
real sockets on 127.0.0.1), in a pool of worker processes. Per cell: intercept rate,
time / oracle, failsafes taken, and setpoints into occupied cells (guard steps sent
although not free, ``trapped``) and harness contacts, which must both be 0.

Cells (a full cross product does not fit a session; the headline cell gets the most
seeds):

* ``headline``: 30 % loss + 200 ms latency + 50 ms jitter + 5 % duplication + 1e-3
  corruption, the demo, ``--seeds`` seeds (default 20). Goal: >= 95 % intercepts.
* ``loss``: {0, 10, 30, 50} % at 0 ms; ``latency``: {100, 200, 300} ms (50 ms jitter) at
  0 % loss; ``dropout``: {1, 5, 10} s of target silence from 5 s; each on the demo with
  ``--sweep-seeds`` seeds (default 3).
* ``missions``: the headline faults on two other missions (the wall with a gap, the
  noisy demo), ``--sweep-seeds`` seeds each.

    .venv/bin/python benchmarks/faults.py [--seeds 20] [--sweep-seeds 3] [--workers 2]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from machine import machine_info  # noqa: E402  (benchmarks/machine.py)

RESULTS = Path(__file__).resolve().parent / "results"
MISSIONS = ROOT / "config" / "missions"
HEADLINE = {"loss": 0.30, "latency_ms": 200.0, "jitter_ms": 50.0, "duplicate": 0.05,
            "corrupt": 1e-3}


def fly(task: dict[str, Any]) -> dict[str, Any]:
    """One engagement (in a worker process)."""
    from companion.mission import load_mission
    from companion.run_commands import demo_engagement
    from sitl_harness.faults import FaultConfig

    mission = load_mission(MISSIONS / task["mission"])
    faults = FaultConfig(seed=task["seed"], **task["faults"],
                         target_dropouts=tuple(tuple(d) for d in task["dropouts"]))
    t0 = time.monotonic()

    async def go():
        stop = asyncio.Event()
        asyncio.get_running_loop().call_later(mission.max_time_s + 60.0, stop.set)
        return await demo_engagement(mission, faults=faults, stop=stop)

    try:
        report, harness = asyncio.run(go())
    except Exception as exc:  # a crash is a result too
        return {**task, "outcome": f"error: {exc!r}", "intercepted": False}
    s = report.summary()
    v = s["vehicles"][0]
    obst = (harness or {}).get("obstacles") or {}
    return {**task, "outcome": report.outcome, "intercepted": v["intercepted"],
            "time_s": v["time_s"], "oracle_s": v["oracle_time_s"],
            "t_over_oracle": (v["time_s"] / v["oracle_time_s"]
                              if v["time_s"] and v["oracle_time_s"] else None),
            "failsafes": s["link"]["failsafes"], "setpoints": s["link"]["setpoints_sent"],
            "rejected": s["link"]["rejected"], "latency_p99_ms": s["link"]["latency_ms"]["p99"],
            "unsafe_setpoints": int(report.guard_actions.get("trapped", 0)),
            "contacts": int(obst.get("contacts", 0)), "wall_s": time.monotonic() - t0}


def tasks(seeds: int, sweep_seeds: int) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []

    def add(cell: str, mission: str, faults: dict, dropouts=(), n: int = sweep_seeds):
        out.extend({"cell": cell, "mission": mission, "faults": faults,
                    "dropouts": list(dropouts), "seed": 1000 + i} for i in range(n))

    add("headline", "demo.yaml", HEADLINE, n=seeds)
    for loss in (0.0, 0.1, 0.3, 0.5):
        add(f"loss {loss:.0%}", "demo.yaml", {"loss": loss})
    for lat in (100.0, 200.0, 300.0):
        add(f"latency {lat:.0f} ms", "demo.yaml", {"latency_ms": lat, "jitter_ms": 50.0})
    for d in (1.0, 5.0, 10.0):
        add(f"dropout {d:.0f} s", "demo.yaml", {}, dropouts=[(5.0, 5.0 + d)])
    add("headline, wall_gap", "obstacles/wall_gap.yaml", HEADLINE)
    add("headline, demo_noisy", "noisy/demo_noisy.yaml", HEADLINE)
    return out


def aggregate(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    cells: dict[str, list[dict[str, Any]]] = {}
    for r in results:
        cells.setdefault(r["cell"], []).append(r)
    rows = []
    for cell, rs in cells.items():
        ratios = [r["t_over_oracle"] for r in rs if r.get("t_over_oracle")]
        fs = [f for r in rs for f in r.get("failsafes", [])]
        rows.append({
            "cell": cell, "mission": rs[0]["mission"], "runs": len(rs),
            "intercept_rate": sum(bool(r["intercepted"]) for r in rs) / len(rs),
            "t_over_oracle_median": float(np.median(ratios)) if ratios else None,
            "t_over_oracle_p90": float(np.percentile(ratios, 90)) if ratios else None,
            "failsafes": len(fs), "failsafe_kinds": sorted({f.split(":")[0] for f in fs}),
            "unsafe_setpoints": sum(r.get("unsafe_setpoints", 0) for r in rs),
            "contacts": sum(r.get("contacts", 0) for r in rs),
            "outcomes": sorted({r["outcome"] for r in rs}),
        })
    return rows


def render(report: dict[str, Any]) -> str:
    m = report["machine"]
    lines = ["# Fault matrix", "",
             "The companion against the SITL harness over loopback UDP (real sockets), "
             "faults injected by the harness on both links in both directions. Headline: "
             "30 % loss + 200 ms latency + 50 ms jitter + 5 % duplication + 1e-3 "
             "corruption.", "",
             f"Machine: {m['platform']}, Python {m['python']}, {m['cpu_count']} CPUs, {m['date']}. "
             f"Wall time {report['wall_s']:.0f} s, {report['workers']} workers.", "",
             "| cell | mission | runs | intercepts | t / t* median | t / t* p90 | failsafes "
             "| unsafe setpoints | contacts | outcomes |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in report["cells"]:
        med = "-" if r["t_over_oracle_median"] is None else f"{r['t_over_oracle_median']:.3f}"
        p90 = "-" if r["t_over_oracle_p90"] is None else f"{r['t_over_oracle_p90']:.3f}"
        lines.append(f"| {r['cell']} | {r['mission']} | {r['runs']} | "
                     f"{r['intercept_rate']:.0%} | {med} | {p90} | {r['failsafes']} "
                     f"({', '.join(r['failsafe_kinds']) or '-'}) | {r['unsafe_setpoints']} | "
                     f"{r['contacts']} | {', '.join(r['outcomes'])} |")
    head = next(r for r in report["cells"] if r["cell"] == "headline")
    lines += ["", f"**Goal** (>= 95 % intercepts at the headline cell): "
              f"{head['intercept_rate']:.0%} over {head['runs']} seeds -> "
              f"{'met' if head['intercept_rate'] >= 0.95 else 'MISSED'}.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="seeds of the headline cell")
    ap.add_argument("--sweep-seeds", type=int, default=3, help="seeds of the other cells")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    todo = tasks(args.seeds, args.sweep_seeds)
    t0 = time.monotonic()
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(fly, todo))
    report = {
        "suite": "faults",
        "machine": machine_info(),
        "workers": args.workers, "wall_s": time.monotonic() - t0,
        "cells": aggregate(results), "runs": results,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "faults.json").write_text(json.dumps(report, indent=1, default=str))
    md = render(report)
    (args.out / "faults.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
