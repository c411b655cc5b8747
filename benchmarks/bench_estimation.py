"""Estimation benchmark: target-tracker quality and what it buys guidance.

Run with ``.venv/bin/python benchmarks/bench_estimation.py`` (options: ``--help``).

For each measurement configuration (position noise sigma in {0, 0.5, 2, 5} m, velocity
noise sigma / 2 m/s, rates {5, 20} Hz, noise seeds 1..``--seeds`` for sigma > 0) it
flies a representative subset of the guidance suite's engagements
(``benchmarks/bench_guidance.py``, imported, not copied: 6 bases, each with and
without rate limits) and the paper's Example 1 case 1
(``config/missions/paper/example1_case1.yaml``, Ts = 0.1 s) with
:func:`companion.sim.offline.simulate`:

* **Guidance**: parallel navigation fed the raw measurement (``estimator="raw"``) and
  the IMM (``"imm"``), the predictive option (``guidance.predictive: true``, IMM) and
  PPN fed the IMM: intercept rate and t / t* (t* = the oracle of docs/spec/guidance-math.md §7)
  over intercepted runs, median and 90th percentile.
* **Estimation quality**, from the recorded steps of parallel navigation fed raw, CV
  (an extra run, ``"cv"``) and IMM: each ``NavStep.target`` (the estimate guidance used
  at step ``k``) against the truth ``result.target.p_at(k)`` / ``v_at(k)``: RMSE of
  position and velocity, and the NEES on [p, v] (6 dof, ``P[:6, :6]``) of the filters.
  The estimate does not depend on the vehicle, so the three runs of a configuration are
  compared over the steps they all flew, and only on unlimited engagements (a -lim
  twin sees the same target and noise). A replay of the IMM run's measurements into a
  fresh navigator adds what ``simulate`` does not expose: the gate's refusals, track
  re-initialisations and the filter's own (posterior) NEES.

To stay near 4 minutes on 2 cores, each suite engagement gets one seed per
configuration (cycling through the seeds across bases; ``--all-seeds`` flies all of
them), Example 1 always gets all seeds, and each run's ``max_time`` is capped at
``min(mission max_time, CAP_FACTOR t* + CAP_PAD_S)``; a run not captured by then is a
miss.

Outputs: Markdown tables on stdout and in ``benchmarks/results/estimation.md``;
``benchmarks/results/estimation.json`` (per run, aggregates, goals, machine info).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from bench_guidance import build_engagements
from machine import machine_info
from scipy.stats import chi2

from companion.mission.loader import parse_mission_text
from companion.navigation.navigator import Navigator, make_estimator
from companion.navigation.scenario import target_trajectory
from companion.navigation.step import nav_params
from companion.sim.offline import simulate
from guidance.oracle import oracle_time_piecewise
from sitl_harness.models.measurement import MeasurementModel

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

RESULTS_DIR = HERE / "results"
EXAMPLE1 = ROOT / "config" / "missions" / "paper" / "example1_case1.yaml"
EXAMPLE1_NAME = "example1_case1"

SIGMAS = (0.0, 0.5, 2.0, 5.0)  # position noise sigma, m; velocity sigma = sigma / 2 m/s
RATES = (5.0, 20.0)  # measurement rate, Hz
SEEDS = 2  # noise seeds per configuration with sigma > 0 (sigma = 0: one run)
GOAL_SEEDS = 4  # at sigma = GOAL_SIGMA every engagement flies this many seeds
CAP_FACTOR = 2.0  # max_time = min(mission max_time, CAP_FACTOR t* + CAP_PAD_S)
CAP_PAD_S = 10.0
GOAL_SIGMA = 2.0
GOAL_RATIO = 1.10  # median t / t* at sigma = GOAL_SIGMA
GOAL_RATE = 0.95  # intercept rate at sigma = GOAL_SIGMA
NEES_DOF = 6
NEES_95 = float(chi2.ppf(0.95, NEES_DOF))  # 12.59: 5 % of a consistent filter's steps above

# A representative subset of the 42 suite engagements (each base with and without
# the M1 = M2 = 0.5 rad/s limits), the shorter ones of each kind to keep the run short:
# constant velocity (level crossing, climbing head-on), steady turns (crossing,
# tail-chase), weaving (head-on) and a pull-up.
DEFAULT_BASES = (
    "level-cross-0.35", "climb-head-0.50",
    "turn-cross-0.80", "turn-tail-0.35",
    "weave-head-0.90", "pullup-head-0.80",
)

# guidance variant: (law, estimator, predictive)
VARIANTS: dict[str, tuple[str, str, bool]] = {
    "parallel/raw": ("parallel", "raw", False),
    "parallel/imm": ("parallel", "imm", False),
    "parallel/imm+pred": ("parallel", "imm", True),
    "ppn/imm": ("ppn", "imm", False),
}
# estimation quality: estimator -> the recorded run it is read from ("parallel/cv" is an
# extra run flown only for this)
ESTIMATORS = {"raw": "parallel/raw", "cv": "parallel/cv", "imm": "parallel/imm"}
CV_RUN = ("parallel", "cv", False)


@dataclass(frozen=True)
class Task:
    engagement: str
    tags: dict[str, Any]
    mission: dict[str, Any]  # the base mission dict (no measurement)
    sigma: float
    rate_hz: float
    seed: int
    oracle_s: float | None  # for ordering only
    estimate: bool  # record steps and measure estimation quality (flies the extra cv run)


def _kind(tags: dict[str, Any]) -> str:
    if tags.get("paper"):
        return "paper"
    if tags["constant_velocity"]:
        return "constant velocity"
    return {"turn": "turning", "helix": "turning", "weave": "weaving"}.get(
        tags["motion"], "other manoeuvre")


def load_engagements(names: list[str] | None) -> list[tuple[str, dict[str, Any], dict]]:
    """(name, tags, mission dict): the chosen suite engagements and Example 1 case 1."""
    suite = {e.name: e for e in build_engagements()}
    if names is None:
        names = [n + s for n in DEFAULT_BASES for s in ("", "-lim")]
    unknown = [n for n in names if n not in suite]
    if unknown:
        raise SystemExit(f"unknown engagements {unknown}; choose from {sorted(suite)}")
    out = [(n, dict(suite[n].tags), suite[n].mission) for n in names]
    ex1 = yaml.safe_load(EXAMPLE1.read_text())
    out.append((EXAMPLE1_NAME, {"paper": True, "motion": "paper", "constant_velocity": False,
                                "limited": False}, ex1))
    return out


def with_measurement(mission: dict[str, Any], sigma: float, rate_hz: float, seed: int,
                     predictive: bool, max_time: float | None) -> dict[str, Any]:
    m = json.loads(json.dumps(mission))  # deep copy of a plain dict
    m["target"]["measurement"] = {"rate_hz": rate_hz, "position_sigma": sigma,
                                  "velocity_sigma": sigma / 2.0, "seed": seed}
    for v in m["vehicles"]:
        v.setdefault("guidance", {})["predictive"] = predictive
    if max_time is not None:
        m["max_time"] = max_time
    return m


def oracle_of(mission_dict: dict[str, Any]) -> tuple[float | None, float]:
    """(t*, the mission's max_time) of a mission dict."""
    mission = parse_mission_text(yaml.safe_dump(mission_dict, sort_keys=False), "<oracle>")
    Ts = mission.sample_time_s
    K = math.ceil(mission.max_time_s / Ts - 1e-9)
    p_G = target_trajectory(mission).positions(K + 1)
    v = mission.vehicles[0]
    t_star = oracle_time_piecewise(p_G, Ts, v.position_m, v.limits.v_max_m_s,
                                   mission.capture_radius_m, mission.max_time_s)
    return t_star, mission.max_time_s


def _estimation_errors(res) -> dict[int, tuple[float, float, float | None]]:
    """Per step k: (|e_p|^2, |e_v|^2, NEES on [p, v] or None) of the estimate used."""
    traj = res.target
    out: dict[int, tuple[float, float, float | None]] = {}
    for s in res.vehicles[0].steps:
        est = s.target
        e = np.concatenate([est.p_m - traj.p_at(s.k), est.v_m_s - traj.v_at(s.k)])
        nees = None
        if est.P is not None:
            try:
                nees = float(e @ np.linalg.solve(est.P[:NEES_DOF, :NEES_DOF], e))
            except np.linalg.LinAlgError:
                nees = math.inf
        out[s.k] = (float(e[:3] @ e[:3]), float(e[3:] @ e[3:]), nees)
    return out


def replay_imm(mission, n_steps: int) -> dict[str, Any]:
    """The IMM's counters (updates, gated, reinits, ...) and its own NEES over the first
    ``n_steps`` of a run.

    :func:`simulate` does not expose its navigator, so the measurements are replayed
    into a fresh one exactly as it feeds them (every sample taken since the last step).
    The NEES here is the filter's posterior at each accepted measurement against the
    truth at that time; the NEES of the steps (``estimation``) is that of the
    estimate guidance used, which the navigator extrapolates between measurements."""
    nav = Navigator(nav_params(mission.vehicles[0], mission.sample_time_s, "parallel"),
                    make_estimator(mission.target.measurement, exact=True, kind="imm"))
    traj = target_trajectory(mission)
    sensor = MeasurementModel(mission.target.measurement, traj)
    Ts = mission.sample_time_s
    last = -1
    nees: list[float] = []
    for k in range(n_steps):
        n_now = sensor.index_at(k * Ts)
        samples = [m for n in range(last + 1, n_now + 1) if (m := sensor.measure(n)) is not None]
        last = max(last, n_now)
        for sample in samples:
            if nav.measure(sample.t_s, sample.p_enu_m, sample.v_enu_m_s,
                           sample.position_cov_diag_m2):
                est = nav.last_estimate
                kk = max(math.floor(sample.t_s / Ts + 1e-9), 0)
                e = np.concatenate([est.p_m - traj.position(sample.t_s),
                                    est.v_m_s - traj.v_at(kk)])
                nees.append(float(e @ np.linalg.solve(est.P[:NEES_DOF, :NEES_DOF], e)))
    return {"counters": dict(nav.estimator.counters), "nees_sum": sum(nees),
            "nees_n": len(nees), "nees_above": sum(x > NEES_95 for x in nees)}


def run_task(task: Task) -> dict[str, Any]:
    """Fly one engagement under one measurement configuration with every variant."""
    t_star, max_time = oracle_of(task.mission)
    cap = max_time if t_star is None else min(max_time, CAP_FACTOR * t_star + CAP_PAD_S)
    runs: dict[str, Any] = {}
    errors: dict[str, dict[int, tuple[float, float, float | None]]] = {}
    todo = list(VARIANTS.items())
    if task.estimate:
        todo.append(("parallel/cv", CV_RUN))
    for name, (law, est, predictive) in todo:
        record = task.estimate and name in ESTIMATORS.values()
        md = with_measurement(task.mission, task.sigma, task.rate_hz, task.seed, predictive,
                              cap)
        mission = parse_mission_text(yaml.safe_dump(md, sort_keys=False),
                                     f"<estimation:{task.engagement}>")
        t0 = time.perf_counter()
        res = simulate(mission, law=law, record=record, estimator=est)
        wall = time.perf_counter() - t0
        run = res.vehicles[0]
        runs[name] = {
            "intercepted": run.intercepted,
            "time_s": run.time_s,
            "oracle_time_s": run.oracle_time_s,
            "time_over_oracle": run.time_over_oracle,
            "miss_distance_m": run.miss_distance_m,
            "steps": res.n_steps,
            "wall_s": wall,
        }
        if record:
            errors[est] = _estimation_errors(res)
            if est == "imm":
                gating = replay_imm(mission, res.n_steps)
    if not errors:
        return {
            "engagement": task.engagement, "tags": task.tags, "sigma_m": task.sigma,
            "velocity_sigma_m_s": task.sigma / 2.0, "rate_hz": task.rate_hz,
            "seed": task.seed, "oracle_time_s": t_star, "max_time_s": cap, "runs": runs,
            "estimation": None,
        }
    # the estimate does not depend on the vehicle: compare over the steps all flew
    common = set.intersection(*(set(e) for e in errors.values()))
    estimation: dict[str, Any] = {}
    for est, per_k in errors.items():
        rows = [per_k[k] for k in common]
        nees = [r[2] for r in rows if r[2] is not None]
        estimation[est] = {
            "n": len(rows),
            "sse_p": sum(r[0] for r in rows),
            "sse_v": sum(r[1] for r in rows),
            "nees_sum": sum(nees) if nees else None,
            "nees_n": len(nees),
            "nees_median": statistics.median(nees) if nees else None,
            "nees_above": sum(x > NEES_95 for x in nees),
        }
    estimation["imm"]["tracker"] = gating
    return {
        "engagement": task.engagement, "tags": task.tags, "sigma_m": task.sigma,
        "velocity_sigma_m_s": task.sigma / 2.0, "rate_hz": task.rate_hz, "seed": task.seed,
        "oracle_time_s": t_star, "max_time_s": cap, "runs": runs, "estimation": estimation,
    }


# ---------------------------------------------------------------- aggregates


def _pct(xs: list[float], q: float) -> float | None:
    return float(np.percentile(xs, q)) if xs else None


def agg_guidance(results: list[dict[str, Any]], variant: str) -> dict[str, Any]:
    runs = [r["runs"][variant] for r in results]
    ratios = [x["time_over_oracle"] for x in runs
              if x["intercepted"] and x["time_over_oracle"] is not None]
    hit = sum(x["intercepted"] for x in runs)
    return {
        "n": len(runs), "intercepted": hit,
        "intercept_rate": hit / len(runs) if runs else None,
        "ratio_median": statistics.median(ratios) if ratios else None,
        "ratio_p90": _pct(ratios, 90),
        "ratio_worst": max(ratios) if ratios else None,
        "missed": sorted({f"{r['engagement']}#{r['seed']}" for r in results
                          if not r["runs"][variant]["intercepted"]}),
    }


def agg_estimation(results: list[dict[str, Any]], est: str) -> dict[str, Any]:
    rows = [r["estimation"][est] for r in results if r["estimation"] is not None]
    n = sum(x["n"] for x in rows)
    nees_n = sum(x["nees_n"] for x in rows)
    per_run_p = [math.sqrt(x["sse_p"] / x["n"]) for x in rows if x["n"]]
    out: dict[str, Any] = {
        "runs": len(rows),
        "steps": n,
        "rmse_p_m": math.sqrt(sum(x["sse_p"] for x in rows) / n) if n else None,
        "rmse_v_m_s": math.sqrt(sum(x["sse_v"] for x in rows) / n) if n else None,
        "rmse_p_median_run_m": statistics.median(per_run_p) if per_run_p else None,
        "nees_mean": (sum(x["nees_sum"] for x in rows if x["nees_sum"] is not None) / nees_n
                      if nees_n else None),
        "nees_above_chi2_95": (sum(x["nees_above"] for x in rows) / nees_n if nees_n else None),
    }
    replays = [x["tracker"] for x in rows if x.get("tracker")]
    if replays:
        counters = [r["counters"] for r in replays]
        tot = {k: sum(c[k] for c in counters) for k in counters[0]}
        seen = tot["updates"] + tot["gated"]
        out["faded_fraction"] = tot.get("faded", 0) / seen if seen else None
        n_post = sum(r["nees_n"] for r in replays)
        out["tracker"] = tot
        out["gated_fraction"] = tot["gated"] / seen if seen else None
        out["reinits_per_run"] = tot["reinits"] / len(counters)
        out["posterior_nees_mean"] = (sum(r["nees_sum"] for r in replays) / n_post
                                      if n_post else None)
        out["posterior_nees_above_chi2_95"] = (sum(r["nees_above"] for r in replays) / n_post
                                               if n_post else None)
    return out


def aggregate(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Per subset ("suite" / Example 1) and (sigma, rate): estimation and guidance."""
    out: dict[str, Any] = {}
    subsets = {
        "suite": lambda r: r["engagement"] != EXAMPLE1_NAME,
        EXAMPLE1_NAME: lambda r: r["engagement"] == EXAMPLE1_NAME,
    }
    for sub, pred in subsets.items():
        cells = []
        for sigma in sorted({r["sigma_m"] for r in results}):
            for rate in sorted({r["rate_hz"] for r in results}):
                rs = [r for r in results if pred(r) and r["sigma_m"] == sigma
                      and r["rate_hz"] == rate]
                if not rs:
                    continue
                cells.append({
                    "sigma_m": sigma, "rate_hz": rate, "runs": len(rs),
                    "seeds": sorted({r["seed"] for r in rs}),
                    "estimation": {e: agg_estimation(rs, e) for e in ESTIMATORS},
                    "guidance": {v: agg_guidance(rs, v) for v in VARIANTS},
                })
        out[sub] = cells
    # estimation by target kind at every sigma (suite only), for the breakdown table
    kinds: dict[str, Any] = {}
    suite = [r for r in results if r["engagement"] != EXAMPLE1_NAME]
    for kind in sorted({_kind(r["tags"]) for r in suite}):
        for sigma in sorted({r["sigma_m"] for r in suite}):
            rs = [r for r in suite if _kind(r["tags"]) == kind and r["sigma_m"] == sigma]
            kinds.setdefault(kind, []).append({
                "sigma_m": sigma, "runs": len(rs),
                "estimation": {e: agg_estimation(rs, e) for e in ESTIMATORS},
                "guidance": {v: agg_guidance(rs, v) for v in VARIANTS},
            })
    out["suite_by_kind"] = kinds
    return out


def goals(results: list[dict[str, Any]], aggregates: dict[str, Any]) -> dict[str, Any]:
    g1 = []
    for cell in aggregates["suite"]:
        if cell["sigma_m"] != GOAL_SIGMA:
            continue
        for v in ("parallel/raw", "parallel/imm", "parallel/imm+pred"):
            a = cell["guidance"][v]
            ok = (a["ratio_median"] is not None and a["ratio_median"] <= GOAL_RATIO
                  and a["intercept_rate"] >= GOAL_RATE)
            g1.append({"rate_hz": cell["rate_hz"], "variant": v,
                       "ratio_median": a["ratio_median"],
                       "intercept_rate": a["intercept_rate"], "met": ok})
    g2 = []
    ex = [r for r in results if r["engagement"] == EXAMPLE1_NAME]
    for sigma in sorted({r["sigma_m"] for r in ex}):
        for rate in sorted({r["rate_hz"] for r in ex}):
            rs = sorted((r for r in ex if r["sigma_m"] == sigma and r["rate_hz"] == rate),
                        key=lambda r: r["seed"])
            if not rs:
                continue

            def times(v: str, rs: list[dict[str, Any]] = rs) -> list[float | None]:
                return [r["runs"][v]["time_s"] if r["runs"][v]["intercepted"] else None
                        for r in rs]

            def med(ts: list[float | None]) -> float:
                return statistics.median(math.inf if t is None else t for t in ts)

            row = {"sigma_m": sigma, "rate_hz": rate, "seeds": [r["seed"] for r in rs],
                   "oracle_time_s": rs[0]["oracle_time_s"], "max_time_s": rs[0]["max_time_s"],
                   "times_s": {v: times(v) for v in VARIANTS}}
            m_ppn = med(times("ppn/imm"))
            for v in ("parallel/imm", "parallel/imm+pred"):
                m_v = med(times(v))
                row[f"{v} median_s"] = None if math.isinf(m_v) else m_v
                row[f"{v} no slower than ppn/imm"] = bool(m_v <= m_ppn) if not (
                    math.isinf(m_v) and math.isinf(m_ppn)) else None
            row["ppn/imm median_s"] = None if math.isinf(m_ppn) else m_ppn
            g2.append(row)
    return {"suite_sigma2": g1, "example1_vs_ppn": g2}


# ---------------------------------------------------------------- report


def _f(x: float | None, spec: str = ".3f") -> str:
    return "-" if x is None else format(x, spec)


def render(report: dict[str, Any]) -> str:
    c = report["config"]
    m = report["machine"]
    agg = report["aggregates"]
    L: list[str] = []
    L.append("# Estimation benchmark")
    L.append("")
    suite_names = c["engagements"][:-1]
    seeds = ("each suite engagement with all of seeds " if c["all_seeds"]
             else "one seed per suite engagement, cycling through seeds ")
    L.append(
        f"{len(suite_names)} guidance-suite engagements ({', '.join(suite_names)}; "
        f"Ts = 0.05 s) plus Example 1 case 1 (Ts = 0.1 s). Position noise sigma in "
        f"{{{', '.join(f'{x:g}' for x in c['sigmas_m'])}}} m, velocity noise sigma/2 m/s, "
        f"rates {{{', '.join(f'{x:g}' for x in c['rates_hz'])}}} Hz. For sigma > 0: "
        f"{seeds}{c['seeds']} (a base and its -lim twin share it), Example 1 with all of "
        f"them; sigma = 0 is flown once. max_time = min(mission, {c['cap_factor']:g} t* + "
        f"{c['cap_pad_s']:g} s); a run not captured by then is a miss.")
    L.append("")
    L.append(f"Machine: {m['platform']}, Python {m['python']}, numpy {m['numpy']}, "
             f"{m['cpu_count']} CPUs, {m['date']}. Wall time {report['wall_s']:.1f} s, "
             f"CPU time {report['cpu_s']:.0f} s ({report['workers']} workers, "
             f"{report['n_tasks']} tasks, "
             f"{report['n_simulations']} simulations; load average at the end "
             f"{report['load_average_end']}).")
    L.append("")
    L.append("## Estimation quality (estimate used by guidance vs truth, per step)")
    L.append("")
    L.append("From the recorded steps of parallel navigation fed each estimator, over the "
             "steps all three runs flew. Only unlimited engagements (a -lim twin sees the "
             "same target and noise). RMSE pooled over all those steps; NEES on [p, v] "
             f"(6 dof; a consistent filter averages 6 and has 5 % of steps above "
             f"{NEES_95:.2f}). raw = the latest measurement extrapolated. RMSE in m and m/s. "
             "NEES cv / imm: of the estimate guidance used at each step (between "
             "measurements the navigator extrapolates the last posterior and holds its "
             "covariance). From a replay of the run's measurements into a fresh IMM: "
             "posterior NEES = the filter's own, at each accepted measurement; gated = share "
             "of measurements the chi-square gate refused; faded = share fused as a manoeuvre "
             "(prior inflated, see estimation/tracker.py); reinits = track "
             "re-initialisations (after 10 gated in a row).")
    L.append("")
    for sub, title in (("suite", "Guidance-suite subset"), (EXAMPLE1_NAME, "Example 1 case 1")):
        L.append(f"### {title}")
        L.append("")
        L.append("| sigma (m) | rate (Hz) | runs | RMSE p raw | RMSE p cv | RMSE p imm | "
                 "RMSE v raw | RMSE v cv | RMSE v imm | NEES cv | NEES imm | "
                 f"imm NEES > {NEES_95:.1f} | imm posterior NEES | posterior > {NEES_95:.1f} | "
                 "imm gated | imm faded | imm reinits/run |")
        L.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
        for cell in agg[sub]:
            e = cell["estimation"]
            L.append(
                f"| {cell['sigma_m']:g} | {cell['rate_hz']:g} | {e['imm']['runs']} | "
                + " | ".join(_f(e[k]["rmse_p_m"]) for k in ESTIMATORS) + " | "
                + " | ".join(_f(e[k]["rmse_v_m_s"]) for k in ESTIMATORS) + " | "
                + f"{_f(e['cv']['nees_mean'], '.1f')} | {_f(e['imm']['nees_mean'], '.1f')} | "
                + f"{_f(e['imm']['nees_above_chi2_95'], '.0%')} | "
                + f"{_f(e['imm'].get('posterior_nees_mean'), '.1f')} | "
                + f"{_f(e['imm'].get('posterior_nees_above_chi2_95'), '.0%')} | "
                + f"{_f(e['imm'].get('gated_fraction'), '.0%')} | "
                + f"{_f(e['imm'].get('faded_fraction'), '.0%')} | "
                + f"{_f(e['imm'].get('reinits_per_run'), '.1f')} |")
        L.append("")
    L.append("### Suite subset by target kind (both rates pooled)")
    L.append("")
    L.append("| kind | sigma (m) | est. runs | RMSE p raw / cv / imm | RMSE v raw / cv / imm | "
             "NEES imm | runs | parallel/imm: hit, t/t* median |")
    L.append("|---|---|---|---|---|---|---|---|")
    for kind, cells in agg["suite_by_kind"].items():
        for cell in cells:
            e = cell["estimation"]
            g = cell["guidance"]["parallel/imm"]
            L.append(
                f"| {kind} | {cell['sigma_m']:g} | {e['imm']['runs']} | "
                + " / ".join(_f(e[k]["rmse_p_m"], ".2f") for k in ESTIMATORS) + " | "
                + " / ".join(_f(e[k]["rmse_v_m_s"], ".2f") for k in ESTIMATORS) + " | "
                + f"{_f(e['imm']['nees_mean'], '.1f')} | {cell['runs']} | "
                + f"{_f(g['intercept_rate'], '.0%')}, {_f(g['ratio_median'], '.4f')} |")
    L.append("")
    L.append("## Guidance (t/t* over intercepted runs)")
    L.append("")
    L.append("`parallel/imm+pred` = parallel navigation with `guidance.predictive: true` fed "
             "the IMM. Cells: intercept rate, median t/t*, p90 t/t*.")
    L.append("")
    for sub, title in (("suite", "Guidance-suite subset"), (EXAMPLE1_NAME, "Example 1 case 1")):
        L.append(f"### {title}")
        L.append("")
        L.append("| sigma (m) | rate (Hz) | runs | " + " | ".join(VARIANTS) + " |")
        L.append("|---|---|---|" + "---|" * len(VARIANTS))
        for cell in agg[sub]:
            cells = []
            for v in VARIANTS:
                a = cell["guidance"][v]
                cells.append(f"{_f(a['intercept_rate'], '.0%')}, {_f(a['ratio_median'])}, "
                             f"{_f(a['ratio_p90'])}")
            L.append(f"| {cell['sigma_m']:g} | {cell['rate_hz']:g} | {cell['runs']} | "
                     + " | ".join(cells) + " |")
        L.append("")
    L.append("## Goals (measured)")
    L.append("")
    L.append(f"**Suite subset, sigma = {GOAL_SIGMA:g} m**: median t/t* <= {GOAL_RATIO:.2f} with "
             f">= {GOAL_RATE:.0%} intercepts.")
    L.append("")
    L.append("| rate (Hz) | variant | intercept rate | median t/t* | goal |")
    L.append("|---|---|---|---|---|")
    for g in report["goals"]["suite_sigma2"]:
        L.append(f"| {g['rate_hz']:g} | {g['variant']} | {_f(g['intercept_rate'], '.0%')} | "
                 f"{_f(g['ratio_median'], '.4f')} | {'met' if g['met'] else 'MISSED'} |")
    L.append("")
    L.append("**Example 1 case 1 (Ts = 0.1 s)**: parallel navigation with the tracker no "
             "slower than PPN with the tracker. Intercept times in s per seed "
             "(`miss` = not captured by max_time); the verdict compares medians over seeds.")
    L.append("")
    L.append("| sigma (m) | rate (Hz) | t* (s) | max_time (s) | " + " | ".join(VARIANTS)
             + " | parallel/imm <= ppn/imm | +pred <= ppn/imm |")
    L.append("|---|---|---|---|" + "---|" * len(VARIANTS) + "---|---|")

    def verdict(x: bool | None) -> str:
        return "n/a (both medians miss)" if x is None else ("yes" if x else "NO")

    for g in report["goals"]["example1_vs_ppn"]:
        cells = [" / ".join("miss" if t is None else f"{t:.1f}" for t in g["times_s"][v])
                 for v in VARIANTS]
        L.append(f"| {g['sigma_m']:g} | {g['rate_hz']:g} | {_f(g['oracle_time_s'], '.2f')} | "
                 f"{_f(g['max_time_s'], '.1f')} | " + " | ".join(cells) + " | "
                 f"{verdict(g['parallel/imm no slower than ppn/imm'])} | "
                 f"{verdict(g['parallel/imm+pred no slower than ppn/imm'])} |")
    L.append("")
    return "\n".join(L)


def git_commit() -> str | None:
    """HEAD of the checkout the benchmark ran from (read-only), None outside git."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                             text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def _clean(x: Any) -> Any:
    """JSON-safe: non-finite floats become None."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    return x


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                    help="worker processes (default: min(2, CPUs))")
    ap.add_argument("--seeds", type=int, default=SEEDS,
                    help=f"noise seeds per configuration with sigma > 0 (default {SEEDS})")
    ap.add_argument("--all-seeds", action="store_true",
                    help="fly every suite engagement with every seed (default: one seed per "
                         "engagement, cycling; Example 1 always gets all)")
    ap.add_argument("--engagements", type=str, default=None,
                    help="comma-separated suite engagement names (default: "
                         "the built-in subset of 12)")
    ap.add_argument("--out", type=Path, default=RESULTS_DIR, help="results directory")
    args = ap.parse_args(argv)

    t_start = time.perf_counter()
    names = None if args.engagements is None else [
        n.strip() for n in args.engagements.split(",") if n.strip()]
    engagements = load_engagements(names)
    oracles = {name: oracle_of(md)[0] for name, _, md in engagements}
    seeds_pos = list(range(1, args.seeds + 1))
    tasks: list[Task] = []
    for i, (name, tags, md) in enumerate(engagements):
        paper = name == EXAMPLE1_NAME
        for sigma in SIGMAS:
            for rate in RATES:
                if sigma == 0.0:
                    seeds = [0]
                elif sigma == GOAL_SIGMA and not paper:  # the goal cells: more runs
                    seeds = list(range(1, max(GOAL_SEEDS, args.seeds) + 1))
                elif paper or args.all_seeds:
                    seeds = seeds_pos
                else:  # one seed per base engagement, shared with its -lim twin
                    seeds = [seeds_pos[(i // 2) % len(seeds_pos)]]
                tasks.extend(Task(name, tags, md, sigma, rate, seed, oracles[name],
                                  estimate=paper or not tags["limited"])
                             for seed in seeds)

    # longest first so the pool's tail is short: Example 1 (its tracker runs often fly
    # to max_time), then by steps to t*
    def cost(t: Task) -> float:
        if t.engagement == EXAMPLE1_NAME:
            return math.inf
        return (t.oracle_s or 100.0) / float(t.mission.get("sample_time", 0.05))

    order = sorted(range(len(tasks)), key=lambda i: -cost(tasks[i]))
    if args.workers > 1:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            done = list(pool.map(run_task, [tasks[i] for i in order], chunksize=1))
    else:
        done = [run_task(tasks[i]) for i in order]
    results = [None] * len(tasks)
    for i, r in zip(order, done, strict=True):
        results[i] = r
    wall = time.perf_counter() - t_start
    cpu = sum(getattr(resource.getrusage(who), f)
              for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
              for f in ("ru_utime", "ru_stime"))

    aggregates = aggregate(results)
    report: dict[str, Any] = {
        "suite": "estimation",
        "machine": machine_info(),
        "git_commit": git_commit(),
        "config": {
            "engagements": [n for n, _, _ in engagements], "sigmas_m": list(SIGMAS),
            "velocity_sigma": "sigma / 2", "rates_hz": list(RATES), "seeds": seeds_pos,
            "all_seeds": args.all_seeds,
            "variants": {k: {"law": v[0], "estimator": v[1], "predictive": v[2]}
                         for k, v in VARIANTS.items()},
            "estimation_runs": ESTIMATORS,
            "cap_factor": CAP_FACTOR, "cap_pad_s": CAP_PAD_S,
            "goal": {"sigma_m": GOAL_SIGMA, "median_ratio": GOAL_RATIO,
                     "intercept_rate": GOAL_RATE},
        },
        "workers": args.workers,
        "n_tasks": len(tasks),
        "n_simulations": sum(len(r["runs"]) for r in results),
        "load_average_end": [round(x, 2) for x in os.getloadavg()],
        "wall_s": wall,
        "cpu_s": cpu,
        "simulate_wall_s": {v: sum(r["runs"][v]["wall_s"] for r in results if v in r["runs"])
                            for v in (*VARIANTS, "parallel/cv")},
        "aggregates": aggregates,
        "goals": goals(results, aggregates),
        "results": results,
    }
    md = render(report)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "estimation.json").write_text(
        json.dumps(_clean(report), indent=2, allow_nan=False) + "\n")
    (args.out / "estimation.md").write_text(md)
    print(md)
    print(f"total wall time {time.perf_counter() - t_start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
