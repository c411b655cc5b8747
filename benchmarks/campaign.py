"""Campaign throughput: engagements per minute per core of ``parnav campaign``'s local
backend on 60 s engagements at 20 Hz (``sample_time: 0.05``), obstacle-free.

Goal (the campaign issue): at least 1000 engagements per minute per core.

Every engagement flies exactly 1200 steps: the target flees on a weave faster than the
vehicle can close within ``max_time: 60`` (the throughput does not depend on whether
it ends in a hit). Two measurement models:

* ``noisy``: 20 Hz measurements with 2 m / 1 m/s noise, so guidance flies on the IMM
  tracker; run i draws seed i (what a campaign is for).
* ``perfect``: the mission's default exact measurement (pass-through estimator). The
  backend flies a noise-free grid point once whatever the number of seeds, so these
  are distinct engagements: a sweep over the target's speed, one run per point.

Each is measured in this process (``--workers 1``: one core, the per-core figure) and
with the process pool over every core (wall-clock engagements per minute divided by
the workers). A cProfile of one noisy engagement splits where the time goes.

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
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
# the repository first: benchmarks/obstacles.py must not shadow the obstacles package
sys.path[:] = [str(ROOT)] + [p for p in sys.path if p != str(ROOT)]
if str(HERE) not in sys.path:
    sys.path.append(str(HERE))

from machine import machine_info  # noqa: E402

from companion.campaign import parse_sweep, plan_campaign  # noqa: E402
from companion.campaign_backends import default_workers, run_local  # noqa: E402
from companion.mission import parse_raw_text  # noqa: E402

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


def _measure(kind: str, n: int, workers: int) -> dict:
    plan = _plan(kind, n)
    load = os.getloadavg()[0]
    c0, t0 = _cpu_s(), time.perf_counter()
    res = run_local(plan, workers=workers)
    wall = time.perf_counter() - t0
    cpu = _cpu_s() - c0
    flown = res.flown
    assert flown == n, (kind, flown, n)
    outcomes = [o for point in res.runs for run in point for o in run]
    per_min = 60.0 * flown / wall
    return {
        "kind": kind, "workers": workers, "engagements": flown, "wall_s": round(wall, 3),
        "engagements_per_min": round(per_min, 1),
        "engagements_per_min_per_core": round(per_min / workers, 1),
        "cpu_s": round(cpu, 3),
        "engagements_per_cpu_min": round(60.0 * flown / cpu, 1),
        "us_per_step": round(1e6 * wall * workers / (flown * STEPS), 1),
        "load_average_before": round(load, 2),
        "intercepted": sum(o.intercepted for o in outcomes),
        "goal_met": per_min / workers >= GOAL,
    }


def _profile() -> list[dict]:
    """Where one noisy engagement spends its time (cumulative, top-level parts)."""
    from companion.campaign import fly

    plan = _plan("noisy", 1)
    mission = plan.points[0].mission()
    fly(mission, 99)  # warm caches and imports
    prof = cProfile.Profile()
    prof.enable()
    fly(mission, 0)
    prof.disable()
    stats = pstats.Stats(prof).stats  # (file, line, name) -> (cc, nc, tt, ct, callers)
    total = max(ct for (_, _, name), (_, _, _, ct, _) in stats.items() if name == "simulate")
    wanted = {
        "tracker update (filterpy IMM)": ("tracker.py", "update"),
        "navigation step (law, limits, LOS covariance)": ("nav_step.py", "nav_step"),
        "  of which LOS covariance": ("los_covariance.py", "los_covariance_from_parts"),
        "  of which rate limits": ("limits.py", "apply_limits"),
        "vehicle model (advance)": ("vehicle.py", "advance"),
        "capture check (step_approach)": ("intercept.py", "step_approach"),
        "measurement model": ("measurement.py", "measure"),
        "oracle": ("oracle.py", "oracle_time_piecewise"),
    }
    out = []
    for label, (file, func) in wanted.items():
        ct = sum(v[3] for (f, _, name), v in stats.items()
                 if f.endswith(file) and name == func)
        out.append({"part": label, "share": round(ct / total, 3)})
    return out


def _markdown(results: list[dict], profile: list[dict], info: dict) -> str:
    lines = [
        "# Campaign throughput (`benchmarks/campaign.py`)",
        "",
        f"Goal: **at least {GOAL:.0f} engagements per minute per core**, 60 s engagements "
        "at 20 Hz (1200 steps), obstacle-free, local backend.",
        "",
        "| measurement | workers | engagements | wall (s) | eng/min | eng/min/core | "
        "eng per CPU-min | us per step | load before | goal |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(
            f"| {r['kind']} | {r['workers']} | {r['engagements']} | {r['wall_s']} | "
            f"{r['engagements_per_min']} | **{r['engagements_per_min_per_core']}** | "
            f"{r['engagements_per_cpu_min']} | {r['us_per_step']} | "
            f"{r['load_average_before']} | {'met' if r['goal_met'] else 'missed'} |")
    lines += [
        "",
        "eng/min/core: wall clock (engagements per minute / workers); eng per CPU-min: "
        "per CPU-second actually used (this process and the pool's workers), which "
        "other load on the machine does not lower. `us per step`: wall x workers per "
        "simulated step.",
        "",
        f"The goal needs {1e6 * 60 / (GOAL * STEPS):.0f} us per simulated step on one core.",
        "",
        "Where one noisy engagement spends its time (cProfile, share of `simulate`):",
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
    ap.add_argument("--noisy", type=int, default=24, help="noisy engagements per measurement")
    ap.add_argument("--perfect", type=int, default=80,
                    help="perfect-measurement engagements per measurement")
    ap.add_argument("--workers", type=int, default=default_workers(),
                    help="workers of the pool measurement (default: every core)")
    args = ap.parse_args()
    results = []
    for kind, n in (("noisy", args.noisy), ("perfect", args.perfect)):
        for workers in sorted({1, args.workers}):
            r = _measure(kind, n * workers, workers)
            print(json.dumps(r), flush=True)
            results.append(r)
    profile = _profile()
    info = machine_info("filterpy", "scipy", "ray", "tqdm")
    RESULTS.mkdir(exist_ok=True)
    payload = {"goal_engagements_per_min_per_core": GOAL, "steps_per_engagement": STEPS,
               "results": results, "profile_noisy": profile, "machine": info}
    (RESULTS / "campaign.json").write_text(json.dumps(payload, indent=2) + "\n")
    md = _markdown(results, profile, info)
    (RESULTS / "campaign.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
