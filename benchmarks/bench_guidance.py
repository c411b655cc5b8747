"""Guidance benchmark suite: every law against a fixed set of engagements.

Run with ``make bench`` or ``.venv/bin/python benchmarks/bench_guidance.py``.

The engagements are generated deterministically below (no randomness): straight
(level, climbing, diving) targets, steady turns, weaving, a climbing turn and pull-up /
push-over manoeuvres; target-to-vehicle speed ratios from 0.2 to 0.9; head-on,
tail-chase and crossing geometries; each once without rate limits and once with
M1 = M2 = 0.5 rad/s. Every engagement is written as a mission dict, dumped to YAML and
parsed by :func:`companion.mission.loader.parse_mission_text`, so it goes through the same
validation as a mission file. Each law (parallel, ppn, apn, pure_pursuit) is flown
with :func:`companion.sim.offline.simulate`; intercept times are reported as ratios to
the oracle of docs/spec/guidance-math.md §7 (a lower bound for any vehicle of the same speed).

Outputs: a Markdown report on stdout, ``benchmarks/results/guidance.json`` (per
engagement and law, aggregates, step timings, machine info) and
``benchmarks/results/guidance.md`` (the same tables).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from machine import machine_info  # benchmarks/machine.py

from companion.mission.loader import parse_mission_text
from companion.navigation.step import nav_params, nav_step
from companion.sim.offline import simulate
from estimation.target_estimate import TargetEstimate
from sitl_harness.models.vehicle import VehicleState

LAWS = ("parallel", "ppn", "apn", "pure_pursuit")
RESULTS_DIR = Path(__file__).resolve().parent / "results"

V_VEHICLE = 20.0  # m/s
SAMPLE_TIME = 0.05  # s
CAPTURE_RADIUS = 1.0  # m
MAX_TIME = 400.0  # s
RATE_LIMIT = 0.5  # rad/s, M1 = M2 in the limited variant
N_NAV = 3.0  # ppn / apn navigation constant
CV_TARGET = 1.005  # parallel on constant-velocity targets without limits: t / t* <= this
P_V0 = (0.0, 0.0, 100.0)  # vehicle start, ENU m

# Target motions: (heading offset expression, flight-path angle offset expression) added
# to the geometry's base heading / flight-path angle. "{h}" / "{g}" are replaced by the
# base angles. Straight motions have a constant velocity vector.
MOTIONS: dict[str, tuple[str, str, bool]] = {
    # name: (heading, flight_path_angle, constant velocity?)
    "level": ("{h}", "{g}", True),
    "climb": ("{h}", "{g} + 0.3", True),
    "dive": ("{h}", "{g} - 0.3", True),
    "turn": ("{h} + 0.1*t", "{g}", False),
    "weave": ("{h} + 0.6*sin(0.5*t)", "{g}", False),
    "helix": ("{h} - 0.12*t", "{g} + 0.2", False),
    "pullup": ("{h}", "{g} + min(0.05*t, 0.4)", False),
    "pushover": ("{h} + 0.3*sin(0.2*t)", "{g} - min(0.04*t, 0.35)", False),
}

# Base engagements: (motion, speed ratio v_G/v_V, geometry, range m, LOS azimuth, LOS
# elevation, aspect offset, vehicle heading offset). Azimuth/elevation place the target
# relative to the vehicle. The aspect offset turns the target's base heading away from
# pure head-on / tail-chase (ignored for crossing); the vehicle heading offset is the
# vehicle's initial heading relative to the LOS azimuth (its flight-path angle starts at
# the LOS elevation), so that the M1/M2 limits matter from the first step.
BASES: list[tuple[str, float, str, float, float, float, float, float]] = [
    ("level", 0.2, "head-on", 1500.0, 0.4, 0.05, 0.0, 0.0),
    ("level", 0.5, "tail-chase", 800.0, -0.7, 0.1, 0.4, 1.0),
    ("level", 0.9, "crossing", 1000.0, 1.2, 0.0, 0.0, 0.0),
    ("level", 0.35, "crossing", 600.0, 2.5, 0.2, 0.0, -1.5),
    ("level", 0.9, "tail-chase", 300.0, 0.0, 0.0, 0.2, 0.0),
    ("level", 0.8, "head-on", 1200.0, -2.0, -0.1, 0.5, 2.5),
    ("climb", 0.65, "crossing", 800.0, 0.9, 0.0, 0.0, 0.6),
    ("climb", 0.2, "tail-chase", 300.0, 1.6, 0.05, 0.0, math.pi),
    ("climb", 0.5, "head-on", 1000.0, -0.3, 0.15, 0.3, 0.0),
    ("dive", 0.35, "head-on", 1100.0, 3.0, 0.2, -0.4, -0.8),
    ("dive", 0.9, "crossing", 600.0, -1.1, 0.1, 0.0, 0.0),
    ("dive", 0.65, "tail-chase", 500.0, 0.5, 0.0, -0.3, 1.2),
    ("turn", 0.5, "head-on", 1000.0, 0.2, 0.0, 0.0, 0.0),
    ("turn", 0.8, "crossing", 700.0, -0.6, 0.05, 0.0, 0.8),
    ("turn", 0.35, "tail-chase", 500.0, 2.0, 0.1, 0.2, -2.0),
    ("weave", 0.5, "crossing", 900.0, 1.0, 0.0, 0.0, 0.0),
    ("weave", 0.9, "head-on", 1500.0, -1.4, 0.05, 0.3, 1.0),
    ("weave", 0.65, "tail-chase", 400.0, 0.3, 0.0, 0.0, 0.0),
    ("helix", 0.65, "crossing", 800.0, -2.4, 0.0, 0.0, -0.5),
    ("pullup", 0.8, "head-on", 900.0, 0.7, 0.0, 0.2, 0.0),
    ("pushover", 0.5, "tail-chase", 600.0, -0.2, 0.1, 0.0, 1.5),
]

GEOMETRY_TAG = {"head-on": "head", "tail-chase": "tail", "crossing": "cross"}


@dataclass
class Engagement:
    name: str
    tags: dict[str, Any]
    mission: dict[str, Any] = field(repr=False)


def _fmt(x: float) -> str:
    return f"{x:.6f}".rstrip("0").rstrip(".")


def _angle_expr(template: str, base: float, key: str) -> str | float:
    expr = template.replace("{" + key + "}", _fmt(base))
    try:
        return float(expr)
    except ValueError:
        return expr


def build_engagements() -> list[Engagement]:
    out: list[Engagement] = []
    for motion, ratio, geometry, rng, az, el, aspect, v_off in BASES:
        p_V0 = np.array(P_V0)
        u = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        p_G0 = p_V0 + rng * u
        if geometry == "head-on":  # target flies down the LOS toward the vehicle
            h0, g0 = az + math.pi + aspect, -el
        elif geometry == "tail-chase":  # target flies away along the LOS
            h0, g0 = az + aspect, el
        else:  # crossing: level, perpendicular to the LOS
            h0, g0 = az + math.pi / 2, 0.0
        h_t, g_t, straight = MOTIONS[motion]
        base_name = f"{motion}-{GEOMETRY_TAG[geometry]}-{ratio:.2f}"
        for limited in (False, True):
            name = base_name + ("-lim" if limited else "")
            limits: dict[str, float] = {"v_max": V_VEHICLE}
            if limited:
                limits.update(M1=RATE_LIMIT, M2=RATE_LIMIT)
            mission = {
                "name": name,
                "frame": "enu",
                "sample_time": SAMPLE_TIME,
                "max_time": MAX_TIME,
                "capture_radius": CAPTURE_RADIUS,
                "vehicles": [{
                    "name": "v1",
                    "position": [float(x) for x in p_V0],
                    "speed": V_VEHICLE,
                    "heading": round(az + v_off, 6),
                    "flight_path_angle": round(el, 6),
                    "limits": limits,
                    "guidance": {"law": "parallel", "case": "auto", "N": N_NAV},
                }],
                "target": {
                    "position": [round(float(x), 6) for x in p_G0],
                    "speed": round(ratio * V_VEHICLE, 6),
                    "heading": _angle_expr(h_t, h0, "h"),
                    "flight_path_angle": _angle_expr(g_t, g0, "g"),
                },
            }
            tags = {
                "motion": motion,
                "constant_velocity": straight,
                "speed_ratio": ratio,
                "geometry": geometry,
                "limited": limited,
                "range_m": rng,
                "aspect_offset_rad": aspect,
                "vehicle_heading_offset_rad": round(v_off, 6),
            }
            out.append(Engagement(name, tags, mission))
    return out


def run_engagement(eng: Engagement) -> dict[str, Any]:
    """Fly one engagement with every law (runs in a worker process)."""
    text = yaml.safe_dump(eng.mission, sort_keys=False)
    mission = parse_mission_text(text, f"<bench:{eng.name}>")
    laws: dict[str, Any] = {}
    for law in LAWS:
        t0 = time.perf_counter()
        res = simulate(mission, law=law, record=False)
        wall = time.perf_counter() - t0
        run = res.vehicles[0]
        ratio = run.time_over_oracle
        laws[law] = {
            "intercepted": run.intercepted,
            "time_s": run.time_s,
            "oracle_time_s": run.oracle_time_s,
            "time_over_oracle": ratio,
            "miss_distance_m": run.miss_distance_m,
            "infeasible_steps": run.infeasible_steps,
            "steps": res.n_steps,
            "wall_s": wall,
        }
    return {"name": eng.name, "tags": eng.tags, "mission": eng.mission, "laws": laws}


# ---------------------------------------------------------------- aggregates


def _pct(xs: list[float], q: float) -> float | None:
    """Linear-interpolated percentile (numpy's default) of a non-empty list."""
    return float(np.percentile(xs, q)) if xs else None


def aggregate(results: list[dict[str, Any]], law: str) -> dict[str, Any]:
    runs = [r["laws"][law] for r in results]
    hit = [x for x in runs if x["intercepted"]]
    ratios = [x["time_over_oracle"] for x in hit if x["time_over_oracle"] is not None]
    missed = [x for x in runs if not x["intercepted"]]
    return {
        "n": len(runs),
        "intercepted": len(hit),
        "missed": len(missed),
        "intercept_rate": len(hit) / len(runs) if runs else None,
        "ratio_median": statistics.median(ratios) if ratios else None,
        "ratio_p90": _pct(ratios, 90),
        "ratio_worst": max(ratios) if ratios else None,
        "miss_median_m": statistics.median(x["miss_distance_m"] for x in runs) if runs else None,
        "miss_median_missed_m": (statistics.median(x["miss_distance_m"] for x in missed)
                                 if missed else None),
        "missed_names": [r["name"] for r in results if not r["laws"][law]["intercepted"]],
        "worst_name": (max(((r["laws"][law]["time_over_oracle"], r["name"]) for r in results
                            if r["laws"][law]["intercepted"]
                            and r["laws"][law]["time_over_oracle"] is not None),
                           default=(None, None))[1]),
    }


SUBSETS: dict[str, Any] = {
    "all": lambda t: True,
    "constant velocity, no limits": lambda t: t["constant_velocity"] and not t["limited"],
    "constant velocity, with limits": lambda t: t["constant_velocity"] and t["limited"],
    "with limits": lambda t: t["limited"],
    "manoeuvring": lambda t: not t["constant_velocity"],
    "manoeuvring, with limits": lambda t: not t["constant_velocity"] and t["limited"],
}


# ---------------------------------------------------------------- step timing


def time_nav_step(calls: int, repeats: int) -> dict[str, float]:
    """Best-of-``repeats`` microseconds per ``nav_step`` call (law + M1/M2 limits)."""
    text = yaml.safe_dump({
        "name": "timing",
        "sample_time": SAMPLE_TIME,
        "vehicles": [{"name": "v1", "position": [0.0, 0.0, 100.0], "speed": V_VEHICLE,
                      "limits": {"M1": RATE_LIMIT, "M2": RATE_LIMIT},
                      "guidance": {"law": "parallel", "case": "auto"}}],
        "target": {"position": [700.0, 400.0, 180.0], "speed": 12.0,
                   "heading": "2.0 + 0.1*t", "flight_path_angle": 0.1},
    })
    mission = parse_mission_text(text, "<bench:timing>")
    vspec = mission.vehicles[0]
    p_V = np.array([0.0, 0.0, 100.0])
    state = VehicleState.initial(p_V, V_VEHICLE, 0.05, 0.6)
    v_G = 12.0 * np.array([math.cos(0.1) * math.cos(2.0), math.cos(0.1) * math.sin(2.0),
                           math.sin(0.1)])
    est = TargetEstimate(10.0, np.array([700.0, 400.0, 180.0]), v_G, np.array([0.3, -0.5, 0.0]))
    out: dict[str, float] = {}
    for law in LAWS:
        params = nav_params(vspec, SAMPLE_TIME, law)
        flight = state.flight
        best = math.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            for k in range(calls):
                nav_step(k, 10.0, p_V, flight, est, params)
            best = min(best, time.perf_counter() - t0)
        out[law] = best / calls * 1e6
    return out


# ---------------------------------------------------------------- report


def _f(x: float | None, spec: str = ".4f") -> str:
    return "-" if x is None else format(x, spec)


def render(report: dict[str, Any]) -> str:
    lines: list[str] = []
    m = report["machine"]
    lines.append("# Guidance benchmark")
    lines.append("")
    lines.append(
        f"{report['n_engagements']} engagements x {len(LAWS)} laws; v_V = {V_VEHICLE:g} m/s, "
        f"T_s = {SAMPLE_TIME:g} s, R = {CAPTURE_RADIUS:g} m, max_time = {MAX_TIME:g} s, "
        f"limits M1 = M2 = {RATE_LIMIT:g} rad/s where limited; N = {N_NAV:g}. "
        f"Ratios t/t* are over intercepted runs (t* = oracle, docs/spec/guidance-math.md §7).")
    lines.append("")
    lines.append(f"Machine: {m['platform']}, Python {m['python']}, numpy {m['numpy']}, "
                 f"{m['cpu_count']} CPUs, {m['date']}. Suite wall time "
                 f"{report['suite_wall_s']:.1f} s ({report['workers']} workers).")
    lines.append("")
    lines.append("## Intercept time over oracle")
    lines.append("")
    lines.append("| subset | law | n | hit | missed | rate | t/t* median | t/t* p90 | "
                 "t/t* worst | miss median (m) | miss median of misses (m) |")
    lines.append("|---|---|---|---|---|---|---|---|---|---|---|")
    for subset, per_law in report["aggregates"].items():
        for law, a in per_law.items():
            lines.append(
                f"| {subset} | {law} | {a['n']} | {a['intercepted']} | {a['missed']} | "
                f"{_f(a['intercept_rate'], '.0%')} | {_f(a['ratio_median'])} | "
                f"{_f(a['ratio_p90'])} | {_f(a['ratio_worst'])} | "
                f"{_f(a['miss_median_m'], '.3f')} | {_f(a['miss_median_missed_m'], '.2f')} |")
    lines.append("")
    c = report["cv_check"]
    verdict = "PASS" if c["pass"] else "FAIL"
    lines.append(
        f"**Target check** (parallel, constant velocity, no limits: t/t* <= {CV_TARGET}): "
        f"max ratio {_f(c['max_ratio'], '.6f')} ({c['worst']}), "
        f"{c['missed']} missed -> {verdict}")
    lines.append("")
    lines.append("## Step timing")
    lines.append("")
    st = report["step_timing"]
    lines.append(f"`nav_step` (law + M1/M2 limits): best of {st['repeats']} x {st['calls']} "
                 "calls on one geometry. Simulated step: `simulate` wall time / steps flown, "
                 "summed over all engagements (includes target trajectory, oracle, "
                 "vehicle model, capture test; measured inside the workers).")
    lines.append("")
    lines.append("| law | nav_step (us) | simulated step (us) | steps flown |")
    lines.append("|---|---|---|---|")
    for law in LAWS:
        lines.append(f"| {law} | {st['nav_step_us'][law]:.1f} | "
                     f"{st['simulated_step_us'][law]:.1f} | {st['steps_flown'][law]} |")
    lines.append("")
    lines.append("## Per engagement (t/t*, or miss distance in m)")
    lines.append("")
    lines.append("| engagement | motion | v_G/v_V | geometry | limited | t* (s) | "
                 + " | ".join(LAWS) + " |")
    lines.append("|---|---|---|---|---|---|" + "---|" * len(LAWS))
    for r in report["engagements"]:
        t = r["tags"]
        cells = []
        for law in LAWS:
            x = r["laws"][law]
            if x["intercepted"] and x["time_over_oracle"] is not None:
                cells.append(f"{x['time_over_oracle']:.4f}")
            elif x["intercepted"]:
                cells.append(f"hit {x['time_s']:.1f} s")
            else:
                cells.append(f"miss {x['miss_distance_m']:.2f}")
        oracle = r["laws"]["parallel"]["oracle_time_s"]
        lines.append(f"| {r['name']} | {t['motion']} | {t['speed_ratio']:.2f} | "
                     f"{t['geometry']} | {'yes' if t['limited'] else 'no'} | "
                     f"{_f(oracle, '.2f')} | " + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                    help="worker processes over engagements (default: min(2, CPUs))")
    ap.add_argument("--calls", type=int, default=5_000,
                    help="nav_step calls per repeat (default 5000)")
    ap.add_argument("--repeats", type=int, default=5, help="nav_step timing repeats")
    ap.add_argument("--out", type=Path, default=RESULTS_DIR, help="results directory")
    args = ap.parse_args(argv)

    t_start = time.perf_counter()
    engagements = build_engagements()
    # Longest first so the pool's tail is short.
    order = sorted(range(len(engagements)), key=lambda i: -engagements[i].tags["range_m"])
    if args.workers > 1:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            done = list(pool.map(run_engagement, [engagements[i] for i in order]))
    else:
        done = [run_engagement(engagements[i]) for i in order]
    by_name = {r["name"]: r for r in done}
    results = [by_name[e.name] for e in engagements]
    suite_wall = time.perf_counter() - t_start

    t0 = time.perf_counter()
    nav_us = time_nav_step(args.calls, args.repeats)
    timing_wall = time.perf_counter() - t0

    aggregates = {
        subset: {law: aggregate([r for r in results if pred(r["tags"])], law) for law in LAWS}
        for subset, pred in SUBSETS.items()
    }
    cv = [r for r in results if SUBSETS["constant velocity, no limits"](r["tags"])]
    cv_ratios = [(r["laws"]["parallel"]["time_over_oracle"], r["name"]) for r in cv
                 if r["laws"]["parallel"]["intercepted"]]
    cv_max = max(cv_ratios, default=(None, None))
    cv_missed = sum(not r["laws"]["parallel"]["intercepted"] for r in cv)
    steps = {law: sum(r["laws"][law]["steps"] for r in results) for law in LAWS}
    walls = {law: sum(r["laws"][law]["wall_s"] for r in results) for law in LAWS}
    report: dict[str, Any] = {
        "suite": "guidance",
        "machine": machine_info(),
        "config": {
            "laws": list(LAWS), "vehicle_speed_m_s": V_VEHICLE, "sample_time_s": SAMPLE_TIME,
            "capture_radius_m": CAPTURE_RADIUS, "max_time_s": MAX_TIME,
            "rate_limit_rad_s": RATE_LIMIT, "N": N_NAV, "cv_target_ratio": CV_TARGET,
        },
        "n_engagements": len(results),
        "workers": args.workers,
        "suite_wall_s": suite_wall,
        "timing_wall_s": timing_wall,
        "cv_check": {
            "max_ratio": cv_max[0], "worst": cv_max[1], "missed": cv_missed,
            "pass": cv_missed == 0 and cv_max[0] is not None and cv_max[0] <= CV_TARGET,
        },
        "aggregates": aggregates,
        "step_timing": {
            "calls": args.calls, "repeats": args.repeats, "nav_step_us": nav_us,
            "simulated_step_us": {law: walls[law] / steps[law] * 1e6 for law in LAWS},
            "steps_flown": steps, "simulate_wall_s": walls,
        },
        "engagements": results,
    }
    md = render(report)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "guidance.json").write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    (args.out / "guidance.md").write_text(md)
    print(md)
    print(f"total wall time {time.perf_counter() - t_start:.1f} s "
          f"(suite {suite_wall:.1f} s, nav_step timing {timing_wall:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
