"""Campaign throughput: engagements per minute per core of ``parnav campaign``'s local
backend on 60 s engagements at 20 Hz (``sample_time: 0.05``), obstacle-free.

Goal (the campaign issue): at least 1000 engagements per minute per core.

Every engagement flies exactly 1200 steps: the target flees on a weave faster than the
vehicle can close within ``max_time: 60`` (the throughput does not depend on whether
it ends in a hit). Two measurement models:

* ``noisy``: 20 Hz measurements with 2 m / 1 m/s noise, so guidance flies on the IMM
  tracker; run i draws seed i (what a campaign is for). Flown by the lockstep engine
  (``companion.campaign.lockstep``, the campaign's default for such a point) and, as the
  same-run baseline, one by one (``--no-lockstep``) on the first seeds, whose outcomes
  are compared run by run.
* ``perfect``: the mission's default exact measurement (pass-through estimator). The
  backend flies a noise-free grid point once whatever the number of seeds, so these
  are distinct engagements: a sweep over the target's speed, one run per point. The
  points differ only in the target's motion, so the lockstep engine flies them in one
  batch per worker; the baseline flies the first points one by one.

Each is measured in this process (``--workers 1``: one core, the per-core figure) and
with the process pool over every core (wall-clock engagements per minute divided by
the workers). A cProfile of one lockstep chunk splits where the time goes.

Writes ``benchmarks/results/campaign.json`` and ``campaign.md``. About 3 minutes on
two cores with the default counts.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import resource
import time
from pathlib import Path

from machine import machine_info

from companion.campaign.backends import default_workers, run_local
from companion.campaign.plan import parse_sweep, plan_campaign, plan_from_file
from companion.mission.loader import parse_raw_text

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

RESULTS = HERE / "results"
GOAL = 1000.0  # engagements per minute per core
STEPS = 1200  # 60 s at 20 Hz

MISSION = """\
name: campaign_bench
sample_time: 0.05
max_time: 60
vehicles:
  - name: chaser
    position: [0, 0, 30]
    speed: 14
    limits: {{v_min: 0.5, v_max: 14, M1: 1.0, M2: 1.2}}
target:
  position: [360, 280, 60]
  speed: 10
  flight_path_angle: "0.1*sin(0.3*t)"
  heading: "0.66 + 0.5*sin(0.25*t)"
{measurement}"""
NOISY = """\
  measurement:
    rate_hz: 20
    position_sigma: 2.0
    velocity_sigma: 1.0
"""


def _plan(kind: str, n: int):
    text = MISSION.format(measurement=NOISY if kind == "noisy" else "")
    raw, lines = parse_raw_text(text, "campaign_bench.yaml")
    if kind == "noisy":
        return plan_campaign(raw, lines, "campaign_bench.yaml", None, n, 0)
    speeds = ",".join(f"{10.0 + 0.01 * i:.2f}" for i in range(n))
    return plan_campaign(raw, lines, "campaign_bench.yaml", None, 1, 0,
                         [parse_sweep(f"target.speed={speeds}")])


def _cpu_s() -> float:
    """CPU seconds of this process and its reaped children (the pool's workers)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _measure(kind: str, n: int, workers: int, lockstep: bool = True) -> dict:
    plan = _plan(kind, n)
    load = os.getloadavg()[0]
    c0, t0 = _cpu_s(), time.perf_counter()
    res = run_local(plan, workers=workers, lockstep=lockstep)
    wall = time.perf_counter() - t0
    cpu = _cpu_s() - c0
    flown = res.flown
    assert flown == n, (kind, flown, n)
    outcomes = [o for point in res.runs for run in point for o in run]
    per_min = 60.0 * flown / wall
    engine = "lockstep" if res.engine["lockstep"] else "single"
    return {
        "kind": kind, "engine": engine, "workers": workers, "engagements": flown,
        "wall_s": round(wall, 3),
        "engagements_per_min": round(per_min, 1),
        "engagements_per_min_per_core": round(per_min / workers, 1),
        "cpu_s": round(cpu, 3),
        "engagements_per_cpu_min": round(60.0 * flown / cpu, 1),
        "us_per_step": round(1e6 * wall * workers / (flown * STEPS), 1),
        "load_average_before": round(load, 2),
        "intercepted": sum(o.intercepted for o in outcomes),
        "diverted": res.engine["diverted"],
        "goal_met": per_min / workers >= GOAL,
        "_runs": res.runs,
    }


def _agreement(a: dict, b: dict) -> dict:
    """Run by run, the lockstep engine against the one-engagement simulator on the
    same seeds: equal outcomes and the largest time / miss differences."""
    pairs = [(x, y) for pa, pb in zip(a["_runs"], b["_runs"], strict=True)
             for ra, rb in zip(pa, pb, strict=True) for x, y in zip(ra, rb, strict=True)]
    same = sum(x.intercepted == y.intercepted for x, y in pairs)
    dt = [abs(x.time_s - y.time_s) for x, y in pairs if x.time_s is not None
          and y.time_s is not None]
    dm = [abs(x.miss_distance_m - y.miss_distance_m) for x, y in pairs]
    return {"runs": len(pairs), "same_outcome": same,
            "intercepted": sum(y.intercepted for _, y in pairs),
            "max_time_diff_s": max(dt, default=0.0),
            "max_miss_diff_m": max(dm, default=0.0)}


def _profile(n: int = 256) -> list[dict]:
    """Where the lockstep engine spends its time on one chunk of ``n`` noisy seeds
    (cProfile, cumulative, top-level parts)."""
    from companion.campaign.lockstep import fly_batch

    plan = _plan("noisy", 1)
    mission = plan.points[0].mission()
    fly_batch(mission, range(1000, 1008))  # warm caches and imports
    prof = cProfile.Profile()
    prof.enable()
    fly_batch(mission, range(n))
    prof.disable()
    stats = pstats.Stats(prof).stats  # (file, line, name) -> (cc, nc, tt, ct, callers)
    total = max(ct for (_, _, name), (_, _, _, ct, _) in stats.items() if name == "fly_batch")
    wanted = {
        "tracker update (batch IMM)": ("batch_tracker.py", "update"),
        "tracker estimate": ("batch_tracker.py", "estimate"),
        "guidance law (command_batch)": (("parallel.py", "baselines.py"), "command_batch"),
        "rate limits (apply_limits_batch)": ("limits.py", "apply_limits_batch"),
        "vehicle model (advance_batch)": ("vehicle.py", "advance_batch"),
        "capture check (step_approach_batch)": ("intercept.py", "step_approach_batch"),
        "measurement noise (noise_block)": ("measurement.py", "noise_block"),
        "oracle": ("oracle.py", "oracle_time_piecewise"),
    }
    out = []
    for label, (files, func) in wanted.items():
        files = (files,) if isinstance(files, str) else files
        ct = sum(v[3] for (f, _, name), v in stats.items()
                 if f.endswith(files) and name == func)
        out.append({"part": label, "share": round(ct / total, 3)})
    return out


def _markdown(results: list[dict], profile: list[dict], info: dict, speedup: float,
              agree: dict, agree_ex1: dict, speedup_perfect: float,
              agree_perfect: dict) -> str:
    lines = [
        "# Campaign throughput (`benchmarks/bench_campaign.py`)",
        "",
        f"Goal: **at least {GOAL:.0f} engagements per minute per core**, 60 s engagements "
        "at 20 Hz (1200 steps), obstacle-free, local backend.",
        "",
        "| measurement | engine | workers | engagements | wall (s) | eng/min | eng/min/core | "
        "eng per CPU-min | us per step | diverted | load before | goal |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(
            f"| {r['kind']} | {r['engine']} | {r['workers']} | {r['engagements']} | "
            f"{r['wall_s']} | {r['engagements_per_min']} | "
            f"**{r['engagements_per_min_per_core']}** | {r['engagements_per_cpu_min']} | "
            f"{r['us_per_step']} | {r['diverted']} | {r['load_average_before']} | "
            f"{'met' if r['goal_met'] else 'missed'} |")
    lines += [
        "",
        "eng/min/core: wall clock (engagements per minute / workers); eng per CPU-min: "
        "per CPU-second actually used (this process and the pool's workers), which "
        "other load on the machine does not lower. `us per step`: wall x workers per "
        "simulated engagement step. `diverted`: runs the lockstep engine handed back "
        "(the track re-initialised), flown one by one and included in the figures.",
        "",
        f"The goal needs {1e6 * 60 / (GOAL * STEPS):.0f} us per simulated step on one core. "
        f"Lockstep against one by one on the same mission and seeds: **{speedup}x** "
        "engagements per CPU-minute. The perfect-measurement rows are a sweep of "
        "noise-free grid points over the target's speed, one engagement each: the "
        "lockstep engine flies points that differ only in the target's motion in one "
        f"batch, **{speedup_perfect}x** the one-by-one rate; "
        f"{agree_perfect['same_outcome']} of {agree_perfect['runs']} equal outcomes, "
        f"largest miss-distance difference {agree_perfect['max_miss_diff_m']:.2e} m.",
        "",
        f"Same seeds, both engines ({agree['runs']} runs): {agree['same_outcome']} equal "
        f"outcomes, largest intercept-time difference {agree['max_time_diff_s']:.2e} s, "
        f"largest miss-distance difference {agree['max_miss_diff_m']:.2e} m. On "
        f"`example1_case1_noisy.yaml` ({agree_ex1['runs']} runs, "
        f"{agree_ex1['intercepted']} intercepts): {agree_ex1['same_outcome']} equal "
        f"outcomes, largest differences {agree_ex1['max_time_diff_s']:.2e} s and "
        f"{agree_ex1['max_miss_diff_m']:.2e} m.",
        "",
        "Where the lockstep engine spends its time on a chunk of 256 seeds (cProfile, "
        "share of `fly_batch`):",
        "",
        "| part | share |",
        "|---|---|",
        *[f"| {p['part']} | {100 * p['share']:.1f} % |" for p in profile],
        "",
        "Machine: " + ", ".join(f"{k} {v}" for k, v in info.items()),
        "",
    ]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--noisy", type=int, default=512,
                    help="noisy engagements per worker, lockstep engine")
    ap.add_argument("--baseline", type=int, default=24,
                    help="noisy engagements flown one by one (the same seeds' baseline)")
    ap.add_argument("--perfect", type=int, default=512,
                    help="perfect-measurement engagements (sweep points) per worker, lockstep")
    ap.add_argument("--perfect-baseline", type=int, default=48,
                    help="perfect-measurement sweep points flown one by one")
    ap.add_argument("--workers", type=int, default=default_workers(),
                    help="workers of the pool measurement (default: every core)")
    args = ap.parse_args()
    results = []
    single = _measure("noisy", args.baseline, 1, lockstep=False)  # the same-run baseline
    for workers in sorted({1, args.workers}):
        r = _measure("noisy", args.noisy * workers, workers)
        results.append(r)
        if workers == 1:
            first = _agreement({"_runs": [p[:args.baseline] for p in r["_runs"]]}, single)
    results.append(single)
    single_perfect = _measure("perfect", args.perfect_baseline, 1, lockstep=False)
    for workers in sorted({1, args.workers}):
        r = _measure("perfect", args.perfect * workers, workers)
        results.append(r)
        if workers == 1:
            first_perfect = _agreement(
                {"_runs": r["_runs"][:args.perfect_baseline]}, single_perfect)
    results.append(single_perfect)
    for r in results:
        r.pop("_runs")
        print(json.dumps(r), flush=True)
    # a second agreement check on a mission that intercepts: the paper's Example 1 with
    # noise (Table 1 case 1, LOS shaping, a manoeuvring target the tracker fades in)
    ex1 = plan_from_file(ROOT / "config" / "missions" / "noisy" / "example1_case1_noisy.yaml",
                         args.baseline, 0)
    agree_ex1 = _agreement({"_runs": run_local(ex1, workers=1).runs},
                           {"_runs": run_local(ex1, workers=1, lockstep=False).runs})
    lock1 = results[0]
    speedup = round(lock1["engagements_per_cpu_min"] / single["engagements_per_cpu_min"], 2)
    perfect1 = next(r for r in results if r["kind"] == "perfect" and r["workers"] == 1
                    and r["engine"] == "lockstep")
    speedup_perfect = round(perfect1["engagements_per_cpu_min"]
                            / single_perfect["engagements_per_cpu_min"], 2)
    profile = _profile()
    info = machine_info("filterpy", "scipy", "ray", "tqdm")
    RESULTS.mkdir(exist_ok=True)
    payload = {"goal_engagements_per_min_per_core": GOAL, "steps_per_engagement": STEPS,
               "results": results, "lockstep_speedup_per_cpu": speedup,
               "lockstep_speedup_per_cpu_perfect": speedup_perfect,
               "lockstep_vs_single": first, "lockstep_vs_single_example1": agree_ex1,
               "lockstep_vs_single_perfect": first_perfect,
               "profile_lockstep": profile, "machine": info}
    (RESULTS / "campaign.json").write_text(json.dumps(payload, indent=2) + "\n")
    md = _markdown(results, profile, info, speedup, first, agree_ex1, speedup_perfect,
                   first_perfect)
    (RESULTS / "campaign.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
