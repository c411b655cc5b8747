"""Planned missions benchmark (issue 15): intercepts, contacts and t / t*_obs offline.

Every obstacle mission in the repository (config/missions/obstacles/*.yaml and the
paper's Example 4) plus a seeded family of random fields (sitl_harness/worlds.py:
walls with gaps at random offsets, U-traps, mazes, sphere and cylinder clutter) is
flown by the offline simulator with the global planner (map.planner defaults) and:

* intercepted or not, and the failsafe that ended a run that was not;
* contacts checked by brute force from the flown track: every step's segment of the
  true positions, swept by the body radius, against every occupied cell
  (:func:`obstacles.brute_force.capsule_hits`), independently of the simulator's own
  FCL count;
* t / t*_obs: the intercept time over the obstacle-aware oracle
  (obstacles/geodesic.py: fast marching over the free space of the vehicle's centre);
* steps per mode, plans made;
* a control flight: the same vehicle and target with the obstacles, the map and the
  geofence taken away, so ``t / t_free`` is what the obstacles cost the planner and the
  guard, and ``t_free / t*`` what the law itself leaves on the table in the open (the
  endgame against a target circling tighter than the vehicle can turn, issue 16).

Goals: intercept rate 100 %, contacts 0, median t / t*_obs <= 1.10, worst <= 1.30.
Outcomes only: the figures do not depend on the machine's speed or load (the runs are
deterministic), so this benchmark may run beside other work.

Writes ``benchmarks/results/planned_missions.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from machine import machine_info  # benchmarks/machine.py

from companion.mission.loader import parse_mission_text
from companion.navigation.world import occupancy_for
from companion.sim.offline import simulate
from obstacles.brute_force import capsule_hits
from obstacles.occupancy import OccupancyMap
from sitl_harness.worlds import world_family

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).resolve().parent / "results"
MISSIONS = ROOT / "config" / "missions"
GOALS = {"intercept_rate": 1.0, "contacts": 0, "median_ratio": 1.10, "worst_ratio": 1.30}


def _brute_contacts(occ: OccupancyMap | None, positions: list[np.ndarray],
                    radius_m: float) -> int:
    """Steps of the true track whose swept body touches an occupied cell (brute force)."""
    if occ is None or len(positions) < 2:
        return 0
    boxes = np.asarray(occ.occupied_boxes, dtype=float)
    return sum(capsule_hits(a, b, radius_m, boxes)
               for a, b in itertools.pairwise(positions))


def _fly(name: str, text: str) -> dict[str, Any]:
    """One mission: simulate with the planner and the oracle; score by brute force."""
    path = MISSIONS / name
    mission = parse_mission_text(text, name, base_dir=path.parent if path.exists() else None)
    t0 = time.perf_counter()
    occ = occupancy_for(mission)  # one map: flown with, then judged against by brute force
    res = simulate(mission, record=True, occupancy=occ, oracle_obstacles=True)
    wall = time.perf_counter() - t0
    v = res.vehicles[0]
    ratio = (v.time_s / v.oracle_obstacles_time_s
             if v.intercepted and v.time_s and v.oracle_obstacles_time_s else None)
    free = simulate(dataclasses.replace(mission, obstacles=(), map=None, geofence=None),
                    record=False).vehicles[0]
    free_time = free.time_s if free.intercepted else None
    return {
        "name": name,
        "intercepted": v.intercepted,
        "failsafe": None if v.ended is None else str(v.ended),
        "time_s": v.time_s,
        "oracle_time_s": v.oracle_time_s,
        "oracle_obstacles_time_s": v.oracle_obstacles_time_s,
        "t_over_t_obs": None if ratio is None else round(ratio, 4),
        "time_free_s": free_time,
        "t_free_over_t_star": (round(free_time / v.oracle_time_s, 4)
                               if free_time and v.oracle_time_s else None),
        "t_over_t_free": (round(v.time_s / free_time, 4)
                          if v.intercepted and v.time_s and free_time else None),
        "collisions": v.collisions,
        "contacts_brute_force": _brute_contacts(occ, v.positions_m,
                                                mission.vehicles[0].radius_m),
        "min_clearance_m": v.min_clearance_m,
        "nav_modes": dict(v.nav_modes),
        "plans": v.plans,
        "wall_s": round(wall, 2),
    }


def _jobs(n_random: int, seed: int) -> list[tuple[str, str]]:
    jobs = [(str(p.relative_to(MISSIONS)), p.read_text())
            for p in sorted((MISSIONS / "obstacles").glob("*.yaml"))]
    jobs.append(("paper/example4.yaml", (MISSIONS / "paper" / "example4.yaml").read_text()))
    jobs += [(f"random/{name}", yaml.safe_dump(m, sort_keys=False))
             for name, m in world_family(n_random, seed)]
    return jobs


def _random(row: dict[str, Any]) -> bool:
    return str(row["name"]).startswith("random/")


def _median_worst(rows: list[dict[str, Any]], key: str) -> tuple[float | None, float | None]:
    xs = [r[key] for r in rows if r.get(key) is not None]
    return ((round(statistics.median(xs), 4), round(max(xs), 4)) if xs else (None, None))


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    ratios = [r["t_over_t_obs"] for r in rows if r["t_over_t_obs"] is not None]
    free_med, free_worst = _median_worst(rows, "t_free_over_t_star")
    cost_med, cost_worst = _median_worst(rows, "t_over_t_free")
    return {
        "runs": len(rows),
        "intercept_rate": sum(r["intercepted"] for r in rows) / max(len(rows), 1),
        "contacts_brute_force": sum(r["contacts_brute_force"] for r in rows),
        "collisions": sum(r["collisions"] for r in rows),
        "median_ratio": round(statistics.median(ratios), 4) if ratios else None,
        "worst_ratio": round(max(ratios), 4) if ratios else None,
        "missed": [r["name"] for r in rows if not r["intercepted"]],
        "free_intercept_rate": (sum(r.get("time_free_s") is not None for r in rows)
                                / max(len(rows), 1)),
        "free_median_ratio": free_med,
        "free_worst_ratio": free_worst,
        "median_over_free": cost_med,
        "worst_over_free": cost_worst,
    }


def _markdown(out: dict[str, Any]) -> str:
    lines = ["# Planned missions (issue 15)", "", f"Machine: {out['machine']}", ""]
    for group, s in out["summary"].items():
        lines.append(f"- {group}: {s['runs']} runs, intercept rate "
                     f"{100 * s['intercept_rate']:.1f} %, contacts (brute force) "
                     f"{s['contacts_brute_force']}, median t / t*_obs {s['median_ratio']}, "
                     f"worst {s['worst_ratio']}; missed: {', '.join(s['missed']) or 'none'}")
        lines.append(f"  - control without obstacles: intercept rate "
                     f"{100 * s['free_intercept_rate']:.1f} %, median t_free / t* "
                     f"{s['free_median_ratio']}, worst {s['free_worst_ratio']}; what the "
                     f"obstacles cost: median t / t_free {s['median_over_free']}, worst "
                     f"{s['worst_over_free']}")
    lines += ["", "| mission | intercepted | t (s) | t* (s) | t*_obs (s) | t / t*_obs | "
              "t_free (s) | t / t_free | "
              "contacts (brute force) | min clearance (m) | modes | plans |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in out["rows"]:
        modes = ", ".join(f"{k} {v}" for k, v in sorted(r["nav_modes"].items()))
        lines.append(f"| {r['name']} | {r['intercepted'] or r['failsafe']} | {r['time_s']} | "
                     f"{r['oracle_time_s']} | {r['oracle_obstacles_time_s']} | "
                     f"{r['t_over_t_obs']} | {r.get('time_free_s')} | {r.get('t_over_t_free')} | "
                     f"{r['contacts_brute_force']} | "
                     f"{r['min_clearance_m']} | {modes} | {r['plans']} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--random", type=int, default=100, help="random fields (default 100)")
    ap.add_argument("--seed", type=int, default=0, help="the family's seed")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    t0 = time.perf_counter()
    jobs = _jobs(args.random, args.seed)
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(_fly, *zip(*jobs, strict=True)))
    for r in rows:
        print(json.dumps(r), file=sys.stderr)
    out = {
        "machine": machine_info(),
        "goals": GOALS,
        "wall_s": round(time.perf_counter() - t0, 1),
        "summary": {
            "repository missions": _summary([r for r in rows if not _random(r)]),
            "random fields": _summary([r for r in rows if _random(r)]),
            "all": _summary(rows),
        },
        "rows": rows,
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "planned_missions.json").write_text(json.dumps(out, indent=1))
    (RESULTS / "planned_missions.md").write_text(_markdown(out))
    print(_markdown(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
