"""Campaign throughput with obstacles: ``parnav campaign``'s local backend (one worker,
this process) against the same engagements flown one by one, as before any caching,
in the same run (issue 15).

Goal: campaigns with obstacles at least ten times the runs per CPU-minute of one by one.

Missions: ``config/missions/obstacles/narrow_gap.yaml`` (and ``u_trap.yaml``) with a
noisy target measurement (20 Hz, 2 m / 1 m/s sigma), so guidance flies on the IMM
tracker and run i draws seed i (what a campaign is for). Obstacle points are never
flown by the lockstep engine (the collision guard searches per engagement): the
campaign flies them one at a time with :func:`companion.campaign.outcome.fly`, sharing
the point's occupancy map, the planner's free spaces and the geodesic field of the
obstacle oracle across its seeds.

* one by one: seeds ``0..N-1``, each engagement completely fresh: a new occupancy map
  (``occupancy_for``), a new ``FreeSpaceCache`` and ``simulate(..., oracle_obstacles=True)``
  (so the free spaces and the oracle's geodesic field are built again every run);
* campaign: seeds ``0..M-1`` through ``run_local(plan, workers=1)`` (in this process; the
  children's CPU time is recorded to show it), the plan built as ``parnav campaign``
  builds it (``plan_campaign`` on the mission file's raw mapping).

Process CPU time is what is compared (the machine may be loaded by other work); wall
time and the load average before / after are recorded. The shared seeds' outcomes are
compared run by run (intercepted, intercept time and miss distance within 1e-9): the
caching must not change results. A cProfile of one warm campaign run splits its time.

Writes ``benchmarks/results/campaign_obstacles.json`` and ``.md``. About 4 minutes on
two cores with the default counts.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import resource
import statistics
import time
from pathlib import Path
from typing import Any

from machine import machine_info

from companion.campaign.backends import run_local
from companion.campaign.outcome import VehicleOutcome, with_seed
from companion.campaign.plan import CampaignPlan, plan_campaign
from companion.mission.loader import load_raw
from companion.mission.model import Mission
from companion.navigation.planning import FreeSpaceCache
from companion.navigation.world import occupancy_for
from companion.sim.offline import simulate

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results"
MISSIONS = ROOT / "config" / "missions" / "obstacles"
GOAL = 10.0  # campaign runs per CPU-minute over one by one
TOL = 1e-9
NOISE = {"rate_hz": 20, "position_sigma": 2.0, "velocity_sigma": 1.0}


def _plan(name: str, runs: int, seed: int = 0) -> CampaignPlan:
    """The campaign plan of ``parnav campaign <name>.yaml --runs runs --seed seed``
    with the noisy measurement added to the mission's raw mapping."""
    path = MISSIONS / f"{name}.yaml"
    raw, lines = load_raw(path)
    raw["target"]["measurement"] = dict(NOISE)
    return plan_campaign(raw, lines, str(path), path.absolute().parent, runs, seed)


def _cpu() -> tuple[float, float]:
    """CPU seconds of this process and of its reaped children."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime, kids.ru_utime + kids.ru_stime


def _one_by_one(mission: Mission, n: int) -> tuple[dict[str, Any], list[VehicleOutcome]]:
    """Seeds ``0..n-1``, each with a fresh map and free-space cache."""
    cpu, wall, outs = [], [], []
    for seed in range(n):
        c0, t0 = time.process_time(), time.perf_counter()
        occ = occupancy_for(mission)
        res = simulate(with_seed(mission, seed), record=False, occupancy=occ,
                       oracle_obstacles=True, free_spaces=FreeSpaceCache())
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - t0)
        (v,) = res.vehicles
        outs.append(VehicleOutcome(v.name, bool(v.intercepted), v.time_s,
                                   float(v.miss_distance_m), v.oracle_time_s,
                                   int(v.collisions), v.oracle_obstacles_time_s))
    total = sum(cpu)
    return {"runs": n, "cpu_s": round(total, 3), "wall_s": round(sum(wall), 3),
            "runs_per_cpu_min": round(60.0 * n / total, 2),
            "cpu_s_per_run_median": round(statistics.median(cpu), 3),
            "cpu_s_per_run": [round(c, 3) for c in cpu]}, outs


def _campaign(plan: CampaignPlan) -> tuple[dict[str, Any], list[VehicleOutcome]]:
    """The plan through the local backend, one worker; per-run CPU from the progress
    callback (the backend reports each run as it finishes)."""
    marks: list[float] = []
    (s0, k0), t0, p0 = _cpu(), time.perf_counter(), time.process_time()
    res = run_local(plan, workers=1, progress=lambda _n: marks.append(time.process_time()))
    wall = time.perf_counter() - t0
    s1, k1 = _cpu()
    cpu, kids = s1 - s0, k1 - k0
    runs = [o for point in res.runs for run in point for o in run]
    assert res.flown == plan.runs == len(runs), (res.flown, plan.runs, len(runs))
    per_run = ([b - a for a, b in zip([p0, *marks[:-1]], marks, strict=True)]
               if len(marks) == plan.runs else [])
    total = cpu + kids
    return {"runs": res.flown, "cpu_s": round(total, 3), "wall_s": round(wall, 3),
            "children_cpu_s": round(kids, 3),
            "runs_per_cpu_min": round(60.0 * res.flown / total, 2),
            "first_run_cpu_s": round(per_run[0], 3) if per_run else None,
            "later_run_cpu_s_median": (round(statistics.median(per_run[1:]), 3)
                                       if len(per_run) > 1 else None),
            "engine": res.engine}, runs


def _agreement(a: list[VehicleOutcome], b: list[VehicleOutcome]) -> dict[str, Any]:
    """Run by run: the same intercept, intercept time and miss distance within TOL."""
    def close(x: float | None, y: float | None) -> bool:
        return (x is None and y is None) or (
            x is not None and y is not None and abs(x - y) <= TOL)

    pairs = list(zip(a, b, strict=False))
    equal = sum(x.intercepted == y.intercepted and close(x.time_s, y.time_s)
                and close(x.miss_distance_m, y.miss_distance_m)
                and x.collisions == y.collisions for x, y in pairs)
    dt = [abs(x.time_s - y.time_s) for x, y in pairs
          if x.time_s is not None and y.time_s is not None]
    dm = [abs(x.miss_distance_m - y.miss_distance_m) for x, y in pairs]
    return {"runs": len(pairs), "equal": equal, "all_equal": equal == len(pairs),
            "intercepted": sum(y.intercepted for _, y in pairs),
            "max_time_diff_s": max(dt, default=0.0), "max_miss_diff_m": max(dm, default=0.0)}


# (label, file suffix, function): cumulative shares of one warm campaign run (`fly`)
PARTS = (
    ("estimation (IMM tracker, _measured)", "sim/offline.py", "_measured"),
    ("global planning (_replanned)", "sim/offline.py", "_replanned"),
    ("collision guard (guard_step)", "obstacles/avoidance.py", "guard_step"),
    ("guidance and path mode (_mode_command)", "navigation/step.py", "_mode_command"),
    ("navigation step, all (Navigator.step)", "navigation/navigator.py", "step"),
    ("vehicle model (advance)", "models/vehicle.py", "advance"),
    ("scoring (EngagementScore.advance)", "navigation/scoring.py", "advance"),
    ("measurement model (measure)", "models/measurement.py", "measure"),
    ("start: re-planner, guard, oracles (_start)", "sim/offline.py", "_start"),
)


def _profile(name: str, seed: int) -> list[dict[str, Any]]:
    """cProfile of one campaign run on a warm point (the map, free spaces and geodesic
    field cached by the campaign just flown, as in a campaign's later runs; called
    before another mission's fresh runs push its geodesic field out of the cache)."""
    plan = _plan(name, 1, seed)
    prof = cProfile.Profile()
    prof.enable()
    run_local(plan, workers=1)
    prof.disable()
    stats = pstats.Stats(prof).stats  # (file, line, name) -> (cc, nc, tt, ct, callers)
    total = max(v[3] for (_, _, fn), v in stats.items() if fn == "fly")
    out = [{"part": label, "share": round(sum(
        v[3] for (f, _, fn), v in stats.items() if f.endswith(suffix) and fn == func)
        / total, 3)} for label, suffix, func in PARTS]
    return sorted(out, key=lambda p: -p["share"])


def _mission(name: str, n: int, m: int) -> dict[str, Any]:
    """One mission: one by one on ``n`` seeds, then the campaign on ``m`` (the first
    ``n`` shared), their rates, ratio and run-by-run agreement."""
    plan = _plan(name, max(m, n))
    load = os.getloadavg()[0]
    single, single_out = _one_by_one(plan.points[0].mission(), n)
    print(name, "one by one", json.dumps(single), flush=True)
    camp, camp_out = _campaign(plan)
    print(name, "campaign", json.dumps(camp), flush=True)
    agree = _agreement(camp_out[:n], single_out)
    speedup = round(camp["runs_per_cpu_min"] / single["runs_per_cpu_min"], 2)
    later = camp["later_run_cpu_s_median"]
    # the ratio a campaign of many runs tends to: every run costs a later run's CPU
    limit = round(single["cpu_s_per_run_median"] / later, 2) if later else None
    return {"mission": f"{name}.yaml", "one_by_one": single, "campaign": camp,
            "speedup_per_cpu": speedup, "goal_met": speedup >= GOAL,
            "speedup_per_cpu_many_runs": limit,
            "agreement": agree, "load_average_before": round(load, 2),
            "load_average_after": round(os.getloadavg()[0], 2)}


def _markdown(payload: dict[str, Any]) -> str:
    rows = payload["missions"]
    lines = [
        "# Campaign throughput with obstacles (`benchmarks/bench_campaign_obstacles.py`)",
        "",
        f"Goal: **campaign runs per CPU-minute at least {GOAL:.0f}x one by one**, the "
        "same mission and seeds in the same run. Noisy target measurement "
        f"({NOISE['rate_hz']} Hz, {NOISE['position_sigma']} m / "
        f"{NOISE['velocity_sigma']} m/s), run i draws seed i. One by one: every run a "
        "fresh occupancy map and free-space cache (the free spaces and the oracle's "
        "geodesic field built again). Campaign: `run_local(plan, workers=1)`, in this "
        "process.",
        "",
        "| mission | one by one: runs | CPU s/run | runs per CPU-min | campaign: runs | "
        "first run CPU s | later runs CPU s (median) | runs per CPU-min | ratio | "
        "ratio, many runs | goal |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        a, b = r["one_by_one"], r["campaign"]
        lines.append(
            f"| {r['mission']} | {a['runs']} | {a['cpu_s_per_run_median']} | "
            f"{a['runs_per_cpu_min']} | {b['runs']} | {b['first_run_cpu_s']} | "
            f"{b['later_run_cpu_s_median']} | {b['runs_per_cpu_min']} | "
            f"**{r['speedup_per_cpu']}x** | {r['speedup_per_cpu_many_runs']}x | "
            f"{'met' if r['goal_met'] else 'missed'} |")
    lines += ["", "ratio, many runs: one by one's CPU per run over the campaign's later "
              "runs' (the first run builds the map, free spaces and geodesic field that "
              "the later runs share), the ratio a campaign of many runs tends to.", ""]
    for r in rows:
        g, b = r["agreement"], r["campaign"]
        lines.append(
            f"{r['mission']}: the {g['runs']} shared seeds, {g['equal']} equal outcomes "
            f"({g['intercepted']} intercepts); largest differences: intercept time "
            f"{g['max_time_diff_s']:.2e} s, miss distance {g['max_miss_diff_m']:.2e} m. "
            f"Campaign wall {b['wall_s']} s, children CPU {b['children_cpu_s']} s "
            f"(in-process), engine {b['engine']}; load average {r['load_average_before']}"
            f" before, {r['load_average_after']} after.")
        lines.append("")
    lines += [
        f"Where one warm campaign run on {payload['profile_mission']} spends its time "
        "(cProfile, cumulative share of `fly`; the navigation step contains the guard "
        "and the guidance rows):",
        "",
        "| part | share |",
        "|---|---|",
        *[f"| {p['part']} | {100 * p['share']:.1f} % |" for p in payload["profile"]],
        "",
        "Machine: " + ", ".join(f"{k} {v}" for k, v in payload["machine"].items()),
        "",
    ]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", type=int, default=8,
                    help="seeds flown one by one, fresh (the campaign's first seeds)")
    ap.add_argument("--runs", type=int, default=24, help="seeds flown by the campaign")
    ap.add_argument("--missions", default="narrow_gap,u_trap",
                    help="comma-separated names in config/missions/obstacles/")
    args = ap.parse_args()
    t0 = time.perf_counter()
    names = [s for s in args.missions.split(",") if s]
    missions, profile = [], []
    for i, name in enumerate(names):
        missions.append(_mission(name, args.baseline, args.runs))
        if i == 0:  # while the point's map, free spaces and geodesic field are cached
            profile = _profile(name, args.runs)
    payload = {"suite": "campaign_obstacles", "goal_speedup_per_cpu": GOAL,
               "tolerance": TOL, "measurement": NOISE, "missions": missions,
               "profile_mission": f"{names[0]}.yaml", "profile": profile,
               "wall_s": round(time.perf_counter() - t0, 1),
               "machine": machine_info("filterpy", "scipy", "python-fcl")}
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "campaign_obstacles.json").write_text(json.dumps(payload, indent=2) + "\n")
    md = _markdown(payload)
    (RESULTS / "campaign_obstacles.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
