"""Fault matrix: the companion against the SITL harness over loopback UDP under link
faults (loss, latency, jitter, duplication, corruption) and target dropouts.

Each engagement is a real ``demo_engagement`` (harness + companion in one event loop,
real sockets on 127.0.0.1), in a pool of worker processes (an engagement runs in real
time and uses about a fifth of a core, so the pool may be larger than the machine).
Per cell: intercept rate, time / oracle, failsafes taken, setpoints into occupied cells
(judged by the harness from the vehicle's true state, :mod:`sitl_harness.contact`;
must be 0), harness contacts (must be 0), and the guard's uncertified steps
(``trapped``: no candidate could be certified free, so it braked).

Three missions: the demo, the wall with a gap, the noisy demo. Cells:

* ``headline``: 30 % loss + 200 ms latency + 50 ms jitter + 5 % duplication + 1e-3
  corruption, on each mission, ``--seeds`` seeds (default 20). Goal: >= 95 % intercepts.
* the grid: loss {0, 10, 30, 50} % x latency {0, 100, 200, 300} ms, always with 5 %
  duplication and 1e-3 corruption, 50 ms jitter where latency > 0, on each mission,
  ``--sweep-seeds`` seeds (default 2) per cell (the headline cell is its 30 %/200 ms).
* ``dropout``: the headline faults plus {1, 5, 10} s of target silence from 5 s, on
  each mission, ``--sweep-seeds`` seeds.

    .venv/bin/python benchmarks/bench_faults.py [--seeds 20] [--sweep-seeds 2] [--workers 6]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from machine import machine_info  # benchmarks/machine.py

ROOT = Path(__file__).resolve().parent.parent

RESULTS = Path(__file__).resolve().parent / "results"
MISSIONS = ROOT / "config" / "missions"
HEADLINE = {"loss": 0.30, "latency_ms": 200.0, "jitter_ms": 50.0, "duplicate": 0.05,
            "corrupt": 1e-3}
FAULT_MISSIONS = ("demo.yaml", "obstacles/wall_gap.yaml", "noisy/demo_noisy.yaml")
LOSSES = (0.0, 0.1, 0.3, 0.5)
LATENCIES_MS = (0.0, 100.0, 200.0, 300.0)
DROPOUTS_S = (1.0, 5.0, 10.0)


def fly(task: dict[str, Any]) -> dict[str, Any]:
    """One engagement (in a worker process)."""
    from companion.cli.run import demo_engagement
    from companion.mission.loader import load_mission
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
            "trapped": int(report.guard_actions.get("trapped", 0)),
            "setpoints_into_occupied": int(obst.get("setpoints_into_occupied", 0)),
            "contacts": int(obst.get("contacts", 0)), "wall_s": time.monotonic() - t0}


def tasks(seeds: int, sweep_seeds: int,
          missions: tuple[str, ...] = FAULT_MISSIONS) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []

    def add(cell: str, mission: str, faults: dict, dropouts=(), n: int = sweep_seeds):
        out.extend({"cell": cell, "mission": mission, "faults": faults,
                    "dropouts": list(dropouts), "seed": 1000 + i} for i in range(n))

    for mission in missions:
        add("headline", mission, HEADLINE, n=seeds)
        for loss in LOSSES:
            for lat in LATENCIES_MS:
                faults = {"loss": loss, "latency_ms": lat, "jitter_ms": 50.0 if lat else 0.0,
                          "duplicate": 0.05, "corrupt": 1e-3}
                if faults != HEADLINE:
                    add(f"loss {loss:.0%}, latency {lat:.0f} ms", mission, faults)
        for d in DROPOUTS_S:
            add(f"headline + dropout {d:.0f} s", mission, HEADLINE, dropouts=[(5.0, 5.0 + d)])
    # the longest runs first, so the pool does not end waiting on one
    return sorted(out, key=lambda t: t["mission"] != "obstacles/wall_gap.yaml")


def aggregate(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    cells: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in results:
        cells.setdefault((r["mission"], r["cell"]), []).append(r)
    rows = []
    for (_, cell), rs in cells.items():
        ratios = [r["t_over_oracle"] for r in rs if r.get("t_over_oracle")]
        fs = [f for r in rs for f in r.get("failsafes", [])]
        rows.append({
            "cell": cell, "mission": rs[0]["mission"], "runs": len(rs),
            "intercept_rate": sum(bool(r["intercepted"]) for r in rs) / len(rs),
            "t_over_oracle_median": float(np.median(ratios)) if ratios else None,
            "t_over_oracle_p90": float(np.percentile(ratios, 90)) if ratios else None,
            "failsafes": len(fs), "failsafe_kinds": sorted({f.split(":")[0] for f in fs}),
            "setpoints_into_occupied": sum(r.get("setpoints_into_occupied", 0) for r in rs),
            "trapped": sum(r.get("trapped", 0) for r in rs),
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
             "corruption. Grid cells carry 5 % duplication and 1e-3 corruption, and 50 ms "
             "jitter where latency > 0. *Into occupied*: setpoints that, judged by the "
             "harness from the vehicle's true state, lead into an occupied cell (must be 0); "
             "*uncertified*: guard steps with no candidate certified free (it braked).", "",
             f"Machine: {m['platform']}, Python {m['python']}, {m['cpu_count']} CPUs, {m['date']}. "
             f"Wall time {report['wall_s']:.0f} s, {report['workers']} workers, "
             f"{len(report['runs'])} engagements.", "",
             "| mission | cell | runs | intercepts | t / t* median | t / t* p90 | failsafes "
             "| into occupied | contacts | uncertified | outcomes |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in report["cells"]:
        med = "-" if r["t_over_oracle_median"] is None else f"{r['t_over_oracle_median']:.3f}"
        p90 = "-" if r["t_over_oracle_p90"] is None else f"{r['t_over_oracle_p90']:.3f}"
        name = f"**{r['cell']}**" if r["cell"] == "headline" else r["cell"]
        lines.append(f"| {r['mission']} | {name} | {r['runs']} | "
                     f"{r['intercept_rate']:.0%} | {med} | {p90} | {r['failsafes']} "
                     f"({', '.join(r['failsafe_kinds']) or '-'}) | "
                     f"{r['setpoints_into_occupied']} | {r['contacts']} | {r['trapped']} | "
                     f"{', '.join(r['outcomes'])} |")
    heads = [r for r in report["cells"] if r["cell"] == "headline"]
    runs = sum(r["runs"] for r in heads)
    rate = sum(r["intercept_rate"] * r["runs"] for r in heads) / max(runs, 1)
    worst = min((r["intercept_rate"] for r in heads), default=0.0)
    into = sum(r["setpoints_into_occupied"] for r in report["cells"])
    contacts = sum(r["contacts"] for r in report["cells"])
    lines += ["", f"**Goal** (>= 95 % intercepts at the headline faults): {rate:.0%} over "
              f"{runs} engagements on {len(heads)} missions (worst mission {worst:.0%}) -> "
              f"{'met' if worst >= 0.95 else 'MISSED'}. Setpoints into occupied cells over "
              f"the whole matrix: {into}; contacts: {contacts}.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="seeds of the headline cell")
    ap.add_argument("--sweep-seeds", type=int, default=2, help="seeds of the other cells")
    ap.add_argument("--workers", type=int, default=3 * (os.cpu_count() or 1),
                    help="engagements at once (each runs in real time on ~0.2 core)")
    ap.add_argument("--out", type=Path, default=RESULTS)
    ap.add_argument("--missions", nargs="+", default=list(FAULT_MISSIONS),
                    help="re-run only these missions ...")
    ap.add_argument("--merge", type=Path, metavar="JSON",
                    help="... keeping the runs of the other missions from this results file")
    args = ap.parse_args(argv)
    todo = tasks(args.seeds, args.sweep_seeds, tuple(args.missions))
    t0 = time.monotonic()
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(fly, todo))
    wall_s = time.monotonic() - t0
    kept: list[dict[str, Any]] = []
    if args.merge is not None:
        old = json.loads(args.merge.read_text())
        kept = [r for r in old["runs"] if r["mission"] not in args.missions]
        wall_s += float(old.get("wall_s", 0.0)) * len(kept) / max(len(old["runs"]), 1)
    results = sorted(kept + results, key=lambda r: FAULT_MISSIONS.index(r["mission"])
                     if r["mission"] in FAULT_MISSIONS else len(FAULT_MISSIONS))
    report = {
        "suite": "faults",
        "machine": machine_info(),
        "workers": args.workers, "wall_s": wall_s,
        "merged_from": None if args.merge is None else {
            "file": args.merge.name, "missions_kept": sorted({r["mission"] for r in kept})},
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
