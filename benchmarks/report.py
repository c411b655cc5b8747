"""Benchmark report: every ``benchmarks/results/*.json`` into the documentation's
benchmark page and the README's headline table.

    .venv/bin/python benchmarks/report.py           # regenerate docs/benchmarks.md and README
    .venv/bin/python benchmarks/report.py --check   # exit 1 if either is stale, write nothing

The page (``docs/benchmarks.md``) gets the full report: an overview, then one section per
suite (one results file): the machine it ran on and when, its headline figures, each a
ratio or a percentile against the baseline measured in the same run (t / t* against the
oracle of the same engagement, FCL against the brute force on the same queries, achieved
against requested rate, the tracker against raw measurements, faulted cells against the
fault-free cell), the detail tables, and whether each stated goal is met. The README gets
one row per suite: its headline figure against its baseline and its goal count. A
results file of a suite this module does not know still appears (machine, scalars,
goal-like entries, small tables), so a new benchmark is never silently left out.

In both files the generated part lies between ``<!-- bench:begin -->`` and
``<!-- bench:end -->``; everything outside the markers is hand-written and left alone.
Only JSON is read: the benchmark modules are never imported. The output depends on the
JSON files only (no clock, no paths), so generating twice gives the same bytes.
"""

from __future__ import annotations

import argparse
import datetime as dt
import difflib
import json
import re
import sys
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results"
README = ROOT / "README.md"
PAGE = ROOT / "docs" / "benchmarks.md"
BEGIN = "<!-- bench:begin -->"
END = "<!-- bench:end -->"

# Goals that no results file records (the benchmark's docstring states them).
COMPANION_GOAL = {"backend": "pymavlink", "rate_hz": 100.0, "p99_ms": 2.0, "sustained": 0.99}
FAULT_GOAL_RATE = 0.95  # headline faults: intercepts on every mission (benchmarks/faults.py)

# Known suites in report order; any other results file follows, by name.
ORDER = ("guidance", "estimation", "obstacles", "companion_loop", "faults", "campaign",
         "campaign_obstacles", "planned_missions", "planning", "guard")


# ---------------------------------------------------------------- formatting helpers

def _num(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def f(x: Any, nd: int = 3) -> str:
    """A number with ``nd`` decimals, ``-`` when missing."""
    if not _num(x):
        return "-" if x is None else str(x)
    return f"{x:.{nd}f}"


def pct(x: Any, nd: int = 0) -> str:
    return f"{100 * x:.{nd}f}%" if _num(x) else "-"


def count(x: Any) -> str:
    if isinstance(x, bool) or x is None:
        return "-" if x is None else str(x)
    return f"{x:,}" if isinstance(x, int) else f(x, 1)


def ratio(num: Any, den: Any) -> float | None:
    return num / den if _num(num) and _num(den) and den else None


def times(x: Any, nd: int = 2) -> str:
    return f"{x:.{nd}f}x" if _num(x) else "-"


def get(d: Any, *keys: Any) -> Any:
    """``d[k0][k1]...`` or None when any step is missing."""
    for k in keys:
        if isinstance(d, dict):
            d = d.get(k)
        elif isinstance(d, list) and isinstance(k, int) and -len(d) <= k < len(d):
            d = d[k]
        else:
            return None
    return d


def cell(x: Any) -> str:
    """A value in a Markdown table cell."""
    if isinstance(x, bool):
        return "yes" if x else "no"
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.4g}" if abs(x) < 1e5 else f"{x:.3e}"
    if isinstance(x, list | tuple):
        return ", ".join(cell(v) for v in x) or "-"
    return str(x).replace("|", "\\|").replace("\n", " ")


def table(head: list[str], rows: Iterable[Iterable[Any]]) -> list[str]:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(c if isinstance(c, str) else cell(c) for c in r) + " |"
            for r in rows]
    return out


def verdict(met: bool | None) -> str:
    return {True: "**met**", False: "**MISSED**", None: "not measured"}[met]


@dataclass
class Goal:
    goal: str  # what is asked
    measured: str  # what this run measured, against what
    met: bool | None  # None: the results file does not have what it takes


@dataclass
class Section:
    suite: str
    title: str
    source: str  # results file name
    machine: dict[str, Any] | None
    wall_s: float | None
    summary: list[str] = field(default_factory=list)  # the page's section
    detail: list[str] = field(default_factory=list)  # the page's section, after the summary
    goals: list[Goal] = field(default_factory=list)
    # the README's row: (headline figure, this run, baseline of the same run)
    headline: tuple[str, str, str] = ("no headline figure", "-", "-")


def machine_line(m: dict[str, Any] | None, wall_s: float | None) -> str:
    if not isinstance(m, dict) or not m:
        return "Machine: not recorded in the results file."
    when = m.get("date")
    try:
        t = dt.datetime.fromisoformat(str(when))
        if t.tzinfo is not None:
            t = t.astimezone(dt.UTC)
        when = t.strftime("%Y-%m-%d %H:%M UTC")
    except ValueError:
        pass
    parts = [str(m.get("platform", "unknown platform"))]
    if m.get("python"):
        parts.append(f"Python {m['python']}")
    known = {"platform", "machine", "processor", "python", "cpu_count", "cpus", "date"}
    parts += [f"{k.replace('_', '-')} {v}" for k, v in m.items() if k not in known]
    cpus = m.get("cpu_count", m.get("cpus"))
    if cpus:
        parts.append(f"{cpus} CPUs")
    line = f"Ran {when or 'at an unrecorded time'} on " + ", ".join(parts)
    if _num(wall_s):
        line += f"; wall time {wall_s:.0f} s"
    return line + "."


# ---------------------------------------------------------------- guidance

LAW_NAMES = {"parallel": "parallel", "ppn": "PPN", "apn": "APN", "pure_pursuit": "pure pursuit"}


def guidance(d: dict[str, Any], sec: Section) -> None:
    sec.title = "Guidance laws against the oracle"
    sec.wall_s = sum(x for x in (d.get("suite_wall_s"), d.get("timing_wall_s")) if _num(x))
    aggs = d.get("aggregates") or {}
    laws = get(d, "config", "laws") or list(next(iter(aggs.values()), {}))
    sec.summary += [
        f"{d.get('n_engagements', '?')} engagements, each flown by every law; per cell: "
        "intercept rate, then t / t* median / p90 over the intercepted runs, where t* is "
        "the time-optimal oracle of the same engagement computed in the same run (1 is "
        "optimal).", ""]
    sec.summary += table(["subset", "n", *(LAW_NAMES.get(law, law) for law in laws)], (
        [subset, count(get(row, laws[0], "n"))]
        + [f"{pct(get(row, law, 'intercept_rate'))} · {f(get(row, law, 'ratio_median'), 4)}"
           f" / {f(get(row, law, 'ratio_p90'), 4)}" for law in laws]
        for subset, row in aggs.items()))
    st = d.get("step_timing") or {}
    base = "ppn" if "ppn" in laws else laws[0] if laws else None
    if st.get("nav_step_us"):
        base_us = get(st, "nav_step_us", base)
        name = LAW_NAMES.get(base, base)
        sec.summary += ["", f"Time per step, one core; each law against {name} timed in the "
                        "same run:", ""]
        sec.summary += table(
            ["law", "nav_step (us)", f"vs {LAW_NAMES.get(base, base)}",
             "simulated step (us)", "steps flown"],
            ([LAW_NAMES.get(law, law), f(get(st, "nav_step_us", law), 1),
              times(ratio(get(st, "nav_step_us", law), base_us)),
              f(get(st, "simulated_step_us", law), 1), count(get(st, "steps_flown", law))]
             for law in laws))
    sec.detail += ["Every subset and law (miss distances in m; worst = largest t / t*):", ""]
    sec.detail += table(
        ["subset", "law", "n", "hit", "rate", "t/t* median", "t/t* p90", "t/t* worst",
         "worst engagement", "miss median", "miss median of misses"],
        ([subset, LAW_NAMES.get(law, law), count(a.get("n")), count(a.get("intercepted")),
          pct(a.get("intercept_rate")), f(a.get("ratio_median"), 4), f(a.get("ratio_p90"), 4),
          f(a.get("ratio_worst"), 4), cell(a.get("worst_name")), f(a.get("miss_median_m")),
          f(a.get("miss_median_missed_m"), 2)]
         for subset, row in aggs.items() for law, a in row.items()))
    cv = d.get("cv_check")
    if isinstance(cv, dict):
        target = get(d, "config", "cv_target_ratio")
        sec.goals.append(Goal(
            f"parallel, constant-velocity targets without limits: every run intercepts, "
            f"worst t / t* <= {f(target, 3)}",
            f"worst {f(cv.get('max_ratio'), 4)} ({cell(cv.get('worst'))}), "
            f"{count(cv.get('missed'))} missed", cv.get("pass")))
    allrow = aggs.get("all") or {}
    par = get(allrow, "parallel", "ratio_median")
    others = {law: get(allrow, law, "ratio_median") for law in laws if law != "parallel"}
    if _num(par) and others:
        sec.goals.append(Goal(
            "parallel's median t / t* over all engagements below every baseline's",
            f"{f(par, 4)} vs " + ", ".join(f"{LAW_NAMES.get(k, k)} {f(v, 4)}"
                                          for k, v in others.items()),
            all(_num(v) and par < v for v in others.values())))
    sec.headline = (
        f"parallel navigation, median t / t* over {d.get('n_engagements', '?')} engagements "
        "(worst on constant-velocity targets without limits)",
        f"{f(par, 4)} (worst {f(get(cv, 'max_ratio'), 4)})",
        ", ".join(f"{LAW_NAMES.get(k, k)} {f(v, 4)}" for k, v in others.items()) or "-")


# ---------------------------------------------------------------- estimation

def estimation(d: dict[str, Any], sec: Section) -> None:
    sec.title = "Target tracker under noisy measurements"
    sec.wall_s = d.get("wall_s")
    goal = get(d, "config", "goal") or {}
    g_sigma, g_ratio, g_rate = (goal.get("sigma_m"), goal.get("median_ratio"),
                                goal.get("intercept_rate"))
    suite = get(d, "aggregates", "suite") or []
    goal_rows = {(g.get("rate_hz"), g.get("variant")): g
                 for g in get(d, "goals", "suite_sigma2") or []}
    sec.summary += [
        f"Guidance-suite subset at position noise sigma = {f(g_sigma, 1)} m (velocity "
        "sigma / 2): the same engagements and noise flown by parallel navigation fed the "
        "raw measurements (the baseline), the IMM tracker and the IMM with prediction, "
        "and by PPN fed the IMM; t / t* against the oracle of each engagement.", ""]
    rows = []
    for c in suite:
        if c.get("sigma_m") != g_sigma:
            continue
        for variant, a in (c.get("guidance") or {}).items():
            g = goal_rows.get((c.get("rate_hz"), variant))
            rows.append([f(c.get("rate_hz"), 0), variant, count(a.get("n")),
                         pct(a.get("intercept_rate")), f(a.get("ratio_median")),
                         f(a.get("ratio_p90")), verdict(g.get("met")) if g else "-"])
    sec.summary += table(["rate (Hz)", "variant", "runs", "intercepts", "t/t* median",
                          "t/t* p90", "goal"], rows)
    ex1 = get(d, "goals", "example1_vs_ppn") or []
    if ex1:
        sec.summary += ["", "Example 1 case 1 (the paper's dithering target): intercept "
                        "time of parallel navigation on the IMM against PPN on the IMM, "
                        "same noise and seeds, and the oracle:", ""]
        sec.summary += table(
            ["sigma (m)", "rate (Hz)", "parallel/IMM median (s)", "PPN/IMM median (s)",
             "parallel / PPN", "oracle (s)", "no slower"],
            ([f(e.get("sigma_m"), 1), f(e.get("rate_hz"), 0),
              f(e.get("parallel/imm median_s"), 1), f(e.get("ppn/imm median_s"), 1),
              times(ratio(e.get("parallel/imm median_s"), e.get("ppn/imm median_s"))),
              f(e.get("oracle_time_s"), 1), cell(e.get("parallel/imm no slower than ppn/imm"))]
             for e in ex1))
    track = []
    for c in suite:
        raw, imm = get(c, "estimation", "raw"), get(c, "estimation", "imm")
        if not c.get("sigma_m") or not raw or not imm:
            continue
        track.append((c, [f(c.get("sigma_m"), 1), f(c.get("rate_hz"), 0),
                          f(raw.get("rmse_p_m")), f(imm.get("rmse_p_m")),
                          times(ratio(imm.get("rmse_p_m"), raw.get("rmse_p_m"))),
                          f(raw.get("rmse_v_m_s")), f(imm.get("rmse_v_m_s")),
                          times(ratio(imm.get("rmse_v_m_s"), raw.get("rmse_v_m_s"))),
                          f(imm.get("nees_mean"), 2), pct(imm.get("nees_above_chi2_95"))]))
    head = ["sigma (m)", "rate (Hz)", "RMSE p raw (m)", "RMSE p IMM", "IMM / raw",
            "RMSE v raw (m/s)", "RMSE v IMM", "IMM / raw", "NEES IMM (6 dof)",
            "NEES > chi2 95%"]
    if track:
        sec.summary += ["", f"Tracking at sigma = {f(g_sigma, 1)} m, suite subset: the "
                        "IMM's error against the raw measurements' over the same steps "
                        "(a consistent filter has NEES 6, 5 % above chi2 95 %):", ""]
        sec.summary += table(head, (r for c, r in track if c.get("sigma_m") == g_sigma))
        sec.detail += ["Tracking at every noise level, suite subset:", ""]
        sec.detail += table(head, (r for _, r in track))
    for rate in sorted({k[0] for k in goal_rows if k[0] is not None}):
        g, raw = goal_rows.get((rate, "parallel/imm")), goal_rows.get((rate, "parallel/raw"))
        if not g:
            continue
        base = (f" (raw measurements: {pct(raw.get('intercept_rate'))}, "
                f"{f(raw.get('ratio_median'))})" if raw else "")
        sec.goals.append(Goal(
            f"sigma = {f(g_sigma, 1)} m, {f(rate, 0)} Hz: parallel/IMM median t / t* <= "
            f"{f(g_ratio, 2)} with >= {pct(g_rate)} intercepts",
            f"{pct(g.get('intercept_rate'))}, {f(g.get('ratio_median'))}{base}", g.get("met")))
    if ex1:
        key = "parallel/imm no slower than ppn/imm"
        ok = [e for e in ex1 if e.get(key)]
        zero = [e for e in ex1 if e.get("sigma_m") == 0]
        sec.goals.append(Goal(
            "Example 1 case 1: parallel/IMM no slower than PPN/IMM (median times)",
            f"met in {len(ok)} of {len(ex1)} (sigma, rate) cells; sigma = 0: " + ", ".join(
                f"{f(e.get('parallel/imm median_s'), 1)} vs {f(e.get('ppn/imm median_s'), 1)} "
                f"s at {f(e.get('rate_hz'), 0)} Hz" for e in zero),
            len(ok) == len(ex1)))
    rates = sorted(k[0] for k in goal_rows if k[1] == "parallel/imm" and _num(k[0]))
    if rates:
        g, raw = goal_rows[(rates[-1], "parallel/imm")], goal_rows.get((rates[-1],
                                                                       "parallel/raw"))
        sec.headline = (
            f"sigma = {f(g_sigma, 1)} m at {f(rates[-1], 0)} Hz: parallel navigation on the "
            "IMM tracker, intercepts and median t / t*",
            f"{pct(g.get('intercept_rate'))}, {f(g.get('ratio_median'))}",
            f"raw measurements {pct(get(raw, 'intercept_rate'))}, "
            f"{f(get(raw, 'ratio_median'))}" if raw else "-")


# ---------------------------------------------------------------- obstacles

FCL_NAMES = {"fcl_octree": "FCL OcTree (auto)", "fcl_boxes": "FCL merged boxes",
             "fcl_boxes_cells": "FCL box per cell"}


def obstacles(d: dict[str, Any], sec: Section) -> None:
    sec.title = "Occupied-cell map and the collision guard"
    sec.wall_s = d.get("wall_s")
    sizes = d.get("sizes") or []
    names = [n for n in FCL_NAMES if any(get(s, "structures", n) for s in sizes)]
    radius, step = get(d, "config", "radius_m"), get(d, "config", "step_m")
    sec.summary += [
        f"Step check (`sweep_hits`, radius {f(radius, 1)} m, {f(step, 0)} m steps near "
        "occupied cells), microseconds per call, each structure on the same queries as "
        "the numpy brute force in the same run; the last column is brute force / OcTree.",
        ""]

    def us(s: dict[str, Any], name: str, kind: str, mode: str = "fast_path") -> Any:
        if name == "brute_force":
            return get(s, "structures", "brute_force", kind, "us")
        return get(s, "structures", name, mode, kind, "us")

    sec.summary += table(
        ["occupied cells", *(FCL_NAMES[n] + " (us)" for n in names), "brute force (us)",
         "brute / OcTree"],
        ([count(s.get("n_occupied")), *(f(us(s, n, "near"), 1) for n in names),
          f(us(s, "brute_force", "near"), 0),
          times(ratio(us(s, "brute_force", "near"), us(s, "fcl_octree", "near")), 0)]
         for s in sizes))
    kinds = ("near", "mission", "long")
    sec.detail += ["Every structure and query kind (`near`: 2 m steps close to a cell, "
                   "`mission`: 2 m steps anywhere, `long`: 50 m steps), us per call and "
                   "speed-up over the brute force of the same run:", ""]
    sec.detail += table(
        ["occupied cells", "structure", "mode", *kinds, *(f"brute / it, {k}" for k in kinds),
         "false negatives", "false positives"],
        ([count(s.get("n_occupied")), n, mode, *(f(us(s, n, k, mode), 1) for k in kinds),
          *(times(ratio(us(s, "brute_force", k), us(s, n, k, mode)), 0) for k in kinds),
          count(sum(get(s, "structures", n, mode, k, "false_negatives") or 0 for k in kinds)),
          count(sum(get(s, "structures", n, mode, k, "false_positives") or 0 for k in kinds))]
         for s in sizes for n in names for mode in ("fast_path", "exact_only")))
    missions = get(d, "mission_figures", "missions") or {}
    fields = get(d, "mission_figures", "random_fields") or {}
    if missions or fields:
        sec.summary += ["", "Missions flown offline with the guard; t* is the obstacle-free "
                        "oracle of the same mission:", ""]
        rows = [[name.removesuffix(".yaml"), cell(m.get("intercepted")),
                 f(m.get("t_over_oracle")), count(m.get("collisions")),
                 f(m.get("min_clearance_m"), 2), f(m.get("guard_us_p50"), 0),
                 f(m.get("guard_us_p99"), 0)] for name, m in missions.items()]
        if fields:
            rows.append([f"{fields.get('n', '?')} random sphere fields",
                         pct(fields.get("intercept_rate")),
                         "median " + f(fields.get("t_over_oracle_median")),
                         count(fields.get("collisions")), f(fields.get("min_clearance_m"), 2),
                         "-", "max " + f(fields.get("guard_us_p99_max"), 0)])
        sec.summary += table(["mission", "intercepted", "t / t*", "collisions",
                              "min clearance (m)", "guard p50 (us)", "guard p99 (us)"], rows)
    for name, g in (d.get("goals") or {}).items():
        if name != "fcl_octree":  # the others are alternatives, in the detail table
            continue
        for what, v in g.items():  # exact_only (no fast path) is a diagnostic
            if not isinstance(v, dict) or not what.startswith("fast_path"):
                continue
            us_key = next((k for k in v if re.fullmatch(r"meets_[\d.]+us", k)), None)
            x_key = next((k for k in v if re.fullmatch(r"meets_[\d.]+x", k)), None)
            cells = v.get("cells_first_last") or ["?", "?"]
            if us_key:
                sec.goals.append(Goal(
                    f"{FCL_NAMES.get(name, name)}, {what}: <= {us_key[6:-2]} us per step "
                    "check at 1e5 cells",
                    f"{f(v.get('us_at_1e5'), 1)} us", v.get(us_key)))
            if x_key:
                sec.goals.append(Goal(
                    f"{FCL_NAMES.get(name, name)}, {what}: at most {x_key[6:-1]}x growth "
                    f"from {count(cells[0])} to {count(cells[-1])} cells",
                    times(v.get("growth_first_to_last")), v.get(x_key)))
    choice = d.get("backend_choice")
    if isinstance(choice, dict):
        sec.goals.append(Goal(
            f"the `auto` backend is the fastest exact one at {count(choice.get('at_cells'))} "
            "cells",
            f"fastest {choice.get('best')}, auto = {choice.get('module_constant')}",
            choice.get("agrees")))
    if sizes:
        fn = sum(get(s, "structures", n, mode, k, "false_negatives") or 0 for s in sizes
                 for n in names for mode in ("fast_path", "exact_only") for k in kinds)
        sec.goals.append(Goal("no false negative against the brute force (every structure)",
                              f"{fn} false negatives", fn == 0))
    if missions or fields:
        coll = [m.get("collisions") for m in missions.values()] + [fields.get("collisions")]
        known = [c for c in coll if _num(c)]
        sec.goals.append(Goal("no collision on any mission flown with the guard",
                              f"{sum(known)} collisions", sum(known) == 0 if known else None))
    if sizes:
        last = sizes[-1]
        octree, brute = us(last, "fcl_octree", "near"), us(last, "brute_force", "near")
        sec.headline = (
            f"step check (`sweep_hits`) at {count(last.get('n_occupied'))} occupied cells, "
            "FCL OcTree",
            f"{f(octree, 1)} us",
            f"brute force {f(brute, 0)} us ({times(ratio(brute, octree), 0)} slower)")


# ---------------------------------------------------------------- companion loop

def companion_loop(d: dict[str, Any], sec: Section) -> None:
    sec.title = "Companion loop over MAVLink"
    runs = d.get("runs") or []
    sec.summary += [
        "The SITL harness in its own process, the companion in the benchmark's; each row "
        "one engaged run: achieved setpoint rate against the requested one, "
        "telemetry-to-setpoint latency and interval jitter as percentiles of the same "
        "run, CPU of the companion process.", ""]
    sec.summary += [
        "Scenario `planning`: a wall blocks the line of sight for the whole run, so the "
        "daemon's planner thread re-plans at 2 Hz throughout (plans made, their cost "
        "p50 / p99 in ms); `open`: no obstacles.", ""]
    sec.summary += table(
        ["scenario", "backend", "requested (Hz)", "achieved (Hz)", "achieved / requested",
         "latency p50 / p99 / max (ms)", "jitter std / p99 (ms)", "CPU %", "plans (ms)"],
        ([cell(r.get("scenario", "open")), cell(r.get("backend")),
          f(r.get("rate_target_hz"), 0), f(r.get("rate_hz"), 2),
          pct(ratio(r.get("rate_hz"), r.get("rate_target_hz")), 1),
          " / ".join(f(get(r, "latency_ms", k)) for k in ("p50", "p99", "max")),
          f"{f(get(r, 'jitter_ms', 'std'))} / {f(get(r, 'jitter_ms', 'p99_abs_dev'))}",
          f(r.get("cpu_percent"), 1), _plans_cell(r.get("planner"))] for r in runs))
    g = COMPANION_GOAL
    run = _loop_run(runs, "open", g["backend"], g["rate_hz"])
    _planning_goals(runs, sec)
    goal = (f"{g['backend']} at {g['rate_hz']:.0f} Hz: sustained (>= {pct(g['sustained'])} "
            f"of the requested rate) with p99 latency <= {g['p99_ms']:g} ms")
    if run is None:
        sec.goals.append(Goal(goal, "no such run", None))
    else:
        achieved, p99 = ratio(run.get("rate_hz"), g["rate_hz"]), get(run, "latency_ms", "p99")
        met = (achieved >= g["sustained"] and p99 <= g["p99_ms"]
               if _num(achieved) and _num(p99) else None)
        sec.goals.append(Goal(goal, f"{f(run.get('rate_hz'), 2)} Hz ({pct(achieved, 2)}), "
                                    f"p99 {f(p99)} ms", met))
        sec.headline = (f"{g['backend']} at {g['rate_hz']:.0f} Hz: achieved setpoint rate, "
                        "p99 latency", f"{pct(achieved, 1)}, p99 {f(p99)} ms",
                        f"requested {g['rate_hz']:.0f} Hz")


def _plans_cell(planner: Any) -> str:
    if not planner:
        return "-"
    return (f"{planner.get('plans')} ({f(get(planner, 'time_ms', 'p50'), 1)} / "
            f"{f(get(planner, 'time_ms', 'p99'), 1)})")


def _loop_run(runs: list, scenario: str, backend: str, rate_hz: float) -> Any:
    return next((r for r in runs if r.get("scenario", "open") == scenario
                 and r.get("backend") == backend and r.get("rate_target_hz") == rate_hz),
                None)


def _planning_goals(runs: list, sec: Section) -> None:
    """Issue 15: while re-planning at 2 Hz, the rate and the p99 latency of each
    pymavlink run within noise of the open run at the same rate (rate >= 99 % of it,
    p99 <= max(1.5 x, + 1 ms))."""
    for rate in (50.0, 100.0):
        open_run = _loop_run(runs, "open", "pymavlink", rate)
        plan_run = _loop_run(runs, "planning", "pymavlink", rate)
        goal = (f"pymavlink at {rate:.0f} Hz while re-planning at 2 Hz: rate and p99 "
                "latency within noise of the open run")
        if open_run is None or plan_run is None:
            sec.goals.append(Goal(goal, "no such run", None))
            continue
        r0, r1 = open_run.get("rate_hz"), plan_run.get("rate_hz")
        p0, p1 = get(open_run, "latency_ms", "p99"), get(plan_run, "latency_ms", "p99")
        met = (r1 >= 0.99 * r0 and p1 <= max(1.5 * p0, p0 + 1.0)
               if all(_num(x) for x in (r0, r1, p0, p1)) else None)
        sec.goals.append(Goal(goal, f"{f(r1, 2)} Hz vs {f(r0, 2)}, p99 {f(p1)} vs {f(p0)} ms",
                              met))


# ---------------------------------------------------------------- fault matrix

GRID = re.compile(r"loss (\d+)%, latency (\d+) ms")


def _mission(c: dict[str, Any]) -> str:
    return str(c.get("mission", "?")).removesuffix(".yaml")


def _rate(c: dict[str, Any], missing: float) -> float:
    r = c.get("intercept_rate")
    return r if _num(r) else missing


def _span(xs: list[Any]) -> str:
    nums = [x for x in xs if _num(x)]
    if not nums:
        return "-"
    lo, hi = min(nums), max(nums)
    return f(lo) if lo == hi else f"{f(lo)}-{f(hi)}"


def faults(d: dict[str, Any], sec: Section) -> None:
    sec.title = "Fault matrix: the companion against the harness under link faults"
    sec.wall_s = d.get("wall_s")
    cells = d.get("cells") or []
    # "headline" once per mission; older runs: "headline" (demo) and "headline, <mission>"
    heads = [c for c in cells if str(c.get("cell")).split(",")[0] == "headline"]
    old = any("unsafe_setpoints" in c for c in cells)

    def baseline(mission: str) -> dict[str, Any] | None:
        for name in ("loss 0%, latency 0 ms", "loss 0%"):  # new grid, old sweep
            for c in cells:
                if c.get("cell") == name and c.get("mission") == mission:
                    return c
        return None

    head = ["mission", "cell", "runs", "intercepts", "t/t* median", "t/t* p90",
            "t/t* median, no loss or latency", "failsafes", "into occupied", "contacts",
            "uncertified"]
    if old:
        head.append("unsafe setpoints")

    def row(c: dict[str, Any]) -> list[str]:
        b = baseline(str(c.get("mission")))
        kinds = c.get("failsafe_kinds") or []
        r = [_mission(c), cell(c.get("cell")), count(c.get("runs")),
             pct(c.get("intercept_rate")), f(c.get("t_over_oracle_median")),
             f(c.get("t_over_oracle_p90")),
             f(b.get("t_over_oracle_median")) if b else "-",
             count(c.get("failsafes")) + (f" ({', '.join(kinds)})" if kinds else ""),
             count(c.get("setpoints_into_occupied")), count(c.get("contacts")),
             count(c.get("trapped"))]
        return [*r, count(c.get("unsafe_setpoints"))] if old else r

    sec.summary += [
        "Headline faults on both links in both directions: 30 % loss + 200 ms latency + "
        "50 ms jitter + 5 % duplication + 1e-3 corruption. t* is the oracle of the same "
        "engagement; *no loss or latency*: the cell of the same mission with "
        "duplication and corruption only, in the same run; *into occupied*: setpoints "
        "the harness judged to lead into an occupied cell; *uncertified*: guard steps "
        "with no candidate certified free (it braked).",
        ""]
    sec.summary += table(head, (row(c) for c in heads))
    rest = [c for c in cells if c not in heads]
    if rest:
        runs = sum(c.get("runs") or 0 for c in rest)
        hit = sum((c.get("intercept_rate") or 0) * (c.get("runs") or 0) for c in rest)
        worst = min(rest, key=lambda c: _rate(c, 1.0))
        below = sum(1 for c in rest if _rate(c, 1.0) < 1)
        sec.summary += ["", f"The other {len(rest)} cells ({runs} runs): "
                        f"{pct(ratio(hit, runs))} intercepts; cells below 100 %: {below}; "
                        f"worst: {worst.get('cell')} on {_mission(worst)} "
                        f"({pct(worst.get('intercept_rate'))}), each in the table below."]
        sec.detail += ["The other cells:", ""]
        sec.detail += table(head, (row(c) for c in rest))
    for mission in dict.fromkeys(str(c.get("mission")) for c in cells):
        grid: dict[tuple[int, int], dict[str, Any]] = {}
        for c in cells:
            m = GRID.fullmatch(str(c.get("cell")))
            if m and c.get("mission") == mission:
                grid[int(m[1]), int(m[2])] = c
        if not grid:
            continue
        for c in heads:  # the headline is the grid's 30 % / 200 ms cell
            if c.get("mission") == mission:
                grid.setdefault((30, 200), c)
        losses, lats = sorted({k[0] for k in grid}), sorted({k[1] for k in grid})
        sec.detail += ["", f"{mission.removesuffix('.yaml')}: intercepts · t / t* median, "
                       "loss (rows) x latency (columns):", ""]
        sec.detail += table(["loss"] + [f"{lat} ms" for lat in lats], (
            [f"{loss}%"] + [f"{pct(get(grid, (loss, lat), 'intercept_rate'))} · "
                            f"{f(get(grid, (loss, lat), 't_over_oracle_median'))}"
                            if (loss, lat) in grid else "-" for lat in lats]
            for loss in losses))
    if heads:
        runs = sum(c.get("runs") or 0 for c in heads)
        worst = min(heads, key=lambda c: _rate(c, 0.0))
        hit = sum((c.get("intercept_rate") or 0) * (c.get("runs") or 0) for c in heads)
        rate = worst.get("intercept_rate")
        sec.goals.append(Goal(
            f">= {pct(FAULT_GOAL_RATE)} intercepts at the headline faults, on every mission",
            f"{pct(ratio(hit, runs))} over {runs} runs on {len(heads)} mission(s); worst "
            f"{_mission(worst)} {pct(rate)}", rate >= FAULT_GOAL_RATE if _num(rate) else None))
        meds = [c.get("t_over_oracle_median") for c in heads]
        bases = [get(baseline(str(c.get("mission"))), "t_over_oracle_median") for c in heads]
        sec.headline = (
            f"headline faults on {len(heads)} mission(s): intercepts, median t / t*",
            f"{pct(ratio(hit, runs))} of {runs} runs, {_span(meds)}",
            f"no loss or latency: {_span(bases)}")
    for key, what in (("setpoints_into_occupied", "no setpoint into an occupied cell"),
                      ("contacts", "no harness contact")):
        vals = [c[key] for c in cells if _num(c.get(key))]
        sec.goals.append(Goal(f"{what}, whole matrix",
                              f"{sum(vals)}" if vals else "not recorded by this run",
                              sum(vals) == 0 if vals else None))


# ---------------------------------------------------------------- any other suite

def _flat(row: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in row.items():
        if isinstance(v, dict):
            out.update({f"{k}.{k2}": v2 for k2, v2 in v.items()
                        if not isinstance(v2, dict | list)})
        elif not isinstance(v, list) or all(not isinstance(x, dict | list) for x in v):
            out[k] = v
    return out


def _goal_like(x: Any, path: str, out: list[Goal], depth: int = 0) -> None:
    """Entries with a boolean ``met`` / ``pass`` / ``meets_*`` / ``*_met`` / ``ok`` key."""
    if depth > 4 or len(out) > 30:
        return
    if isinstance(x, dict):
        flags = {k: v for k, v in x.items() if isinstance(v, bool)
                 and (k in ("met", "pass", "passed", "ok") or k.startswith("meets")
                      or k.endswith("_met"))}
        if flags:
            scal = ", ".join(f"{k} {cell(v)}" for k, v in x.items()
                             if k not in flags and not isinstance(v, dict | list))
            for k, v in flags.items():
                name = path if k in ("met", "pass", "passed", "ok") else f"{path}: {k}"
                out.append(Goal(name or "goal", scal or "-", v))
        for k, v in x.items():
            if isinstance(v, dict | list):
                _goal_like(v, f"{path}/{k}" if path else str(k), out, depth + 1)
    elif isinstance(x, list):
        for i, v in enumerate(x[:50]):
            _goal_like(v, f"{path}[{i}]", out, depth + 1)


def generic(d: dict[str, Any], sec: Section) -> None:
    sec.title = sec.suite.replace("_", " ").capitalize()
    sec.wall_s = d.get("wall_s")
    sec.summary += [f"No dedicated section in `benchmarks/report.py` yet; what "
                    f"`{sec.source}` holds:", ""]
    scalars = [(k, v) for k, v in d.items()
               if k not in ("suite", "machine") and not isinstance(v, dict | list)]
    if scalars:
        sec.summary += table(["key", "value"], scalars)
    for k, v in d.items():
        if isinstance(v, list) and v and all(isinstance(r, dict) for r in v):
            if len(v) > 40:
                sec.detail += ["", f"`{k}`: {len(v)} rows (see the results file)."]
                continue
            rows = [_flat(r) for r in v]
            cols = list(dict.fromkeys(c for r in rows for c in r))[:12]
            sec.summary += ["", f"`{k}`:", ""]
            sec.summary += table(cols, ([cell(r.get(c)) for c in cols] for r in rows))
        elif isinstance(v, dict) and k != "machine":
            flat = _flat(v)
            if flat and len(flat) <= 40:
                sec.detail += ["", f"`{k}`:", ""]
                sec.detail += table(["key", "value"], flat.items())
    _goal_like(d.get("goals", d) if isinstance(d.get("goals"), dict | list) else d, "",
               sec.goals)


# ---------------------------------------------------------------- campaigns

def campaign(d: dict[str, Any], sec: Section) -> None:
    sec.title = "Campaign throughput"
    rows = d.get("results") or []
    goal = d.get("goal_engagements_per_min_per_core")
    steps = d.get("steps_per_engagement")
    sec.wall_s = sum(r["wall_s"] for r in rows if _num(r.get("wall_s"))) or None
    sec.summary += [
        f"Obstacle-free engagements of {count(steps)} steps (60 s at 20 Hz), local "
        "backend. Noisy measurement (a campaign: the noise re-drawn per run): the "
        "lockstep engine (a chunk of runs per numpy call) against the one-engagement "
        "simulator on the same seeds in the same run. Perfect measurement: a sweep of "
        "noise-free grid points over the target's speed, one engagement each (points "
        "that differ only in the target's motion share a lockstep batch), against the "
        "first points one by one.", ""]
    sec.summary += table(
        ["measurement", "engine", "workers", "engagements", "eng/min/core",
         "eng per CPU-min", "us per step", "diverted"],
        ([cell(r.get("kind")), cell(r.get("engine", "single")), cell(r.get("workers")),
          count(r.get("engagements")), f"**{f(r.get('engagements_per_min_per_core'), 1)}**",
          f(r.get("engagements_per_cpu_min"), 1), f(r.get("us_per_step"), 1),
          cell(r.get("diverted"))] for r in rows))
    checks = (
        ("lockstep_vs_single", "lockstep_speedup_per_cpu", "Lockstep against one by one"),
        ("lockstep_vs_single_perfect", "lockstep_speedup_per_cpu_perfect",
         "Perfect-measurement sweep, lockstep against one by one"),
        ("lockstep_vs_single_example1", None, "The same check on the paper's Example 1 "
         "with noise (Table 1 case 1, LOS shaping, a manoeuvring target)"))
    for key, speedup, label in checks:
        a = d.get(key) or {}
        if not a:
            continue
        rate = (f" **{times(d.get(speedup))}** engagements per CPU-minute;"
                if speedup else "")
        sec.summary += [
            "", f"{label}:{rate} {count(a.get('runs'))} runs of the same seeds, "
            f"{cell(a.get('intercepted'))} intercepts, {count(a.get('same_outcome'))} equal "
            f"outcomes; largest differences: intercept time {cell(a.get('max_time_diff_s'))} "
            f"s, miss distance {cell(a.get('max_miss_diff_m'))} m."]
    prof = d.get("profile_noisy") or d.get("profile_lockstep") or []
    if prof:
        sec.detail += table(["part of a lockstep chunk", "share"],
                            ([cell(p.get("part")), pct(p.get("share"), 1)] for p in prof))
    for kind in dict.fromkeys(r.get("kind") for r in rows):
        best = max((r for r in rows if r.get("kind") == kind),
                   key=lambda r: r.get("engagements_per_min_per_core") or 0.0)
        rate = best.get("engagements_per_min_per_core")
        what = ("campaign runs, noisy measurement" if kind == "noisy" else
                f"a sweep of noise-free points ({kind} measurement)")
        sec.goals.append(Goal(
            f">= {f(goal, 0)} engagements per minute per core, {what}",
            f"{f(rate, 1)} ({cell(best.get('engine', 'single'))}, "
            f"{cell(best.get('workers'))} worker(s))",
            rate >= goal if _num(rate) and _num(goal) else None))
    lock = [r for r in rows if r.get("kind") == "noisy" and r.get("engine") == "lockstep"]
    single = [r for r in rows if r.get("kind") == "noisy" and r.get("engine") != "lockstep"]
    if lock and single:
        best = max(lock, key=lambda r: r.get("engagements_per_min_per_core") or 0.0)
        sec.headline = (
            "lockstep engine, noisy campaign runs: engagements per minute per core",
            f(best.get("engagements_per_min_per_core"), 1),
            f"one by one on the same seeds "
            f"{f(single[0].get('engagements_per_min_per_core'), 1)} "
            f"({times(d.get('lockstep_speedup_per_cpu'))} per CPU-minute)")


def campaign_obstacles(d: dict[str, Any], sec: Section) -> None:
    """Issue 15: campaigns with obstacles against one by one, the same seeds."""
    sec.title = "Campaign throughput with obstacles"
    rows = d.get("missions") or []
    goal = d.get("goal_speedup_per_cpu")
    sec.wall_s = d.get("wall_s")
    noise = d.get("measurement") or {}
    sec.summary += [
        "Obstacle missions with a noisy target measurement "
        f"({cell(noise.get('rate_hz'))} Hz, {cell(noise.get('position_sigma'))} m / "
        f"{cell(noise.get('velocity_sigma'))} m/s; run i draws seed i): the campaign's "
        "local backend (one worker, in-process; the point's map, free spaces and "
        "geodesic field shared by its runs) against the same seeds flown one by one, "
        "each with a fresh map and free-space cache, in the same run. Process CPU time. "
        "Ratio, many runs: one by one's CPU per run over the campaign's later runs' (the "
        "first builds what the later share), the ratio a long campaign tends to.",
        ""]
    sec.summary += table(
        ["mission", "one by one: runs", "CPU s per run", "runs per CPU-min",
         "campaign: runs", "first run CPU s", "later runs CPU s (median)",
         "runs per CPU-min", "ratio", "ratio, many runs", "equal outcomes"],
        ([cell(r.get("mission")), count(get(r, "one_by_one", "runs")),
          f(get(r, "one_by_one", "cpu_s_per_run_median"), 2),
          f(get(r, "one_by_one", "runs_per_cpu_min"), 1), count(get(r, "campaign", "runs")),
          f(get(r, "campaign", "first_run_cpu_s"), 2),
          f(get(r, "campaign", "later_run_cpu_s_median"), 2),
          f(get(r, "campaign", "runs_per_cpu_min"), 1),
          f"**{times(r.get('speedup_per_cpu'))}**", times(r.get("speedup_per_cpu_many_runs")),
          f"{count(get(r, 'agreement', 'equal'))} of {count(get(r, 'agreement', 'runs'))}"]
         for r in rows))
    prof = d.get("profile") or []
    if prof:
        sec.detail += [f"One warm campaign run on {cell(d.get('profile_mission'))} "
                       "(cProfile, cumulative share of `fly`):", ""]
        sec.detail += table(["part of a campaign run", "share"],
                            ([cell(p.get("part")), pct(p.get("share"), 1)] for p in prof))
    for r in rows:
        x = r.get("speedup_per_cpu")
        sec.goals.append(Goal(
            f">= {f(goal, 0)}x runs per CPU-minute against one by one "
            f"({cell(r.get('mission'))})", times(x),
            x >= goal if _num(x) and _num(goal) else None))
        a = r.get("agreement") or {}
        sec.goals.append(Goal(
            f"outcomes equal run by run, within {cell(d.get('tolerance'))} "
            f"({cell(r.get('mission'))})",
            f"{count(a.get('equal'))} of {count(a.get('runs'))}",
            a.get("all_equal") if isinstance(a.get("all_equal"), bool) else None))
    if rows:
        first = rows[0]
        sec.headline = (
            f"campaign with obstacles ({cell(first.get('mission'))}): runs per CPU-minute",
            f"{f(get(first, 'campaign', 'runs_per_cpu_min'), 1)} "
            f"({times(first.get('speedup_per_cpu'))})",
            f"one by one on the same seeds {f(get(first, 'one_by_one', 'runs_per_cpu_min'), 1)}")


# ---------------------------------------------------------------- planned missions

def planned_missions(d: dict[str, Any], sec: Section) -> None:
    """Issue 15: every obstacle mission and the random family, offline, planner on."""
    sec.title = "Planned missions (global planner, offline)"
    groups = d.get("summary") or {}
    sec.summary += [
        "Every obstacle mission in the repository and a seeded family of random fields "
        "(walls with gaps, U-traps, mazes, clutter; `sitl_harness/worlds.py`) flown by the "
        "offline simulator with the global planner; contacts checked by brute force from "
        "the flown track; t / t*_obs against the obstacle-aware oracle. The control "
        "flies each engagement again with the obstacles taken away: t_free / t* is what "
        "the law leaves in the open, t / t_free what the obstacles cost.", ""]
    sec.summary += table(
        ["group", "runs", "intercepts", "contacts (brute force)", "median t / t*_obs",
         "worst", "control: intercepts, median t_free / t*", "median t / t_free",
         "missed"],
        ([cell(name), count(g.get("runs")), pct(g.get("intercept_rate"), 1),
          cell(g.get("contacts_brute_force")), f(g.get("median_ratio")),
          f(g.get("worst_ratio")),
          f"{pct(g.get('free_intercept_rate'), 1)}, {f(g.get('free_median_ratio'))}",
          f(g.get("median_over_free")),
          ", ".join(g.get("missed") or []) or "none"]
         for name, g in groups.items()))
    sec.detail += table(
        ["mission", "intercepted", "t (s)", "t*_obs (s)", "t / t*_obs", "t_free (s)",
         "t / t_free", "contacts", "plans"],
        ([cell(r.get("name")), cell(r.get("intercepted") or r.get("failsafe")),
          f(r.get("time_s"), 2), f(r.get("oracle_obstacles_time_s"), 2),
          f(r.get("t_over_t_obs")), f(r.get("time_free_s"), 2), f(r.get("t_over_t_free")),
          cell(r.get("contacts_brute_force")),
          cell(r.get("plans"))] for r in d.get("rows") or []))
    a = groups.get("all") or {}
    goals = d.get("goals") or {}
    rate, contacts = a.get("intercept_rate"), a.get("contacts_brute_force")
    med, worst = a.get("median_ratio"), a.get("worst_ratio")
    sec.goals += [
        Goal("intercept rate 100 % (all runs)", pct(rate, 1),
             rate >= 1.0 if _num(rate) else None),
        Goal("contacts 0 (brute force, all runs)", cell(contacts),
             contacts == 0 if _num(contacts) else None),
        Goal(f"median t / t*_obs <= {f(goals.get('median_ratio'), 2)}", f(med),
             med <= goals.get("median_ratio", 1.10) if _num(med) else None),
        Goal(f"worst t / t*_obs <= {f(goals.get('worst_ratio'), 2)}", f(worst),
             worst <= goals.get("worst_ratio", 1.30) if _num(worst) else None),
    ]
    repo = groups.get("repository missions") or {}
    sec.headline = (
        f"{count(a.get('runs'))} obstacle runs (repository missions + random fields): "
        "intercepts, median t / t*_obs", f"{pct(rate, 1)}, {f(med)}",
        f"repository missions alone {pct(repo.get('intercept_rate'), 1)}, "
        f"{f(repo.get('median_ratio'))}")


SUITES: dict[str, Callable[[dict[str, Any], Section], None]] = {
    "guidance": guidance, "estimation": estimation, "obstacles": obstacles,
    "companion_loop": companion_loop, "faults": faults, "campaign": campaign,
    "planned_missions": planned_missions, "campaign_obstacles": campaign_obstacles,
}


# ---------------------------------------------------------------- assembling

def load_sections(results: Path) -> list[Section]:
    sections = []
    for path in sorted(results.glob("*.json")):
        sec = Section(suite=path.stem, title=path.stem, source=path.name, machine=None,
                      wall_s=None)
        try:
            d = json.loads(path.read_text())
            if not isinstance(d, dict):
                raise ValueError("not a JSON object")
        except (OSError, ValueError) as exc:
            sec.summary = [f"Could not be read: {exc}."]
            sec.goals = [Goal("readable results file", "unreadable", False)]
            sections.append(sec)
            continue
        sec.suite = str(d.get("suite") or path.stem)
        sec.machine = d.get("machine") if isinstance(d.get("machine"), dict) else None
        render = SUITES.get(sec.suite) or SUITES.get(path.stem) or generic
        try:
            render(d, sec)
        except Exception as exc:  # a changed layout must not hide the suite
            sec.summary = [f"Not understood by `benchmarks/report.py` ({exc!r}); shown "
                           "generically:", ""]
            sec.detail, sec.goals = [], []
            generic(d, sec)
        sections.append(sec)
    rank = {s: i for i, s in enumerate(ORDER)}
    return sorted(sections, key=lambda s: (rank.get(s.suite, len(ORDER)), s.suite, s.source))


def _goal_count(sec: Section) -> str:
    if not sec.goals:
        return "no goal recorded"
    met = sum(g.met is True for g in sec.goals)
    missed = sum(g.met is False for g in sec.goals)
    unknown = len(sec.goals) - met - missed
    return (f"{met} of {len(sec.goals)} met" + (f", **{missed} missed**" if missed else "")
            + (f", {unknown} not measured" if unknown else ""))


def render_section(sec: Section, level: int, detail: bool) -> list[str]:
    lines = [f"{'#' * level} {sec.title} (`{sec.source}`)", "",
             machine_line(sec.machine, sec.wall_s), ""]
    lines += sec.summary
    if detail and sec.detail:
        lines += ["", *sec.detail]
    if sec.goals:
        lines += ["", *table(["goal", "measured in the same run", "verdict"],
                             ([g.goal, g.measured, verdict(g.met)] for g in sec.goals))]
    return [*lines, ""]


def overview(sections: list[Section]) -> list[str]:
    def when(sec: Section) -> str:
        return machine_line(sec.machine, None).removeprefix("Ran ").split(" on ")[0]

    return table(["suite", "results file", "ran", "goals"],
                 ([sec.title, f"`{sec.source}`", when(sec), _goal_count(sec)]
                  for sec in sections))


def _join(lines: list[str]) -> str:
    """Lines joined, runs of blank lines collapsed to one, no trailing blank line."""
    out: list[str] = []
    for line in lines:
        if line or (out and out[-1]):
            out.append(line)
    return "\n".join(out).rstrip("\n")


GENERATED = ("<!-- generated by benchmarks/report.py from benchmarks/results/*.json: "
             "edit those, not this -->")


def page_block(sections: list[Section]) -> str:
    """docs/benchmarks.md's block: the overview, then every suite with its detail."""
    lines = [GENERATED, "", *overview(sections), ""]
    for sec in sections:
        lines += render_section(sec, 3, detail=True)
    return _join(lines)


def readme_block(sections: list[Section]) -> str:
    """The README's block: one row per suite, its headline figure against its baseline."""
    def day(sec: Section) -> str:
        return machine_line(sec.machine, None).removeprefix("Ran ").split(" ")[0]

    lines = [GENERATED, ""]
    lines += table(["suite", "headline figure", "this run", "baseline in the same run",
                    "goals", "ran"],
                   ([sec.suite, *sec.headline, _goal_count(sec), day(sec)]
                    for sec in sections))
    lines += ["", "Every table, the machine of each run and every goal: "
              "[docs/benchmarks.md](docs/benchmarks.md)."]
    return _join(lines)


def replace_block(text: str, block: str) -> str:
    """``text`` with the part between the markers replaced by ``block``."""
    if text.count(BEGIN) != 1 or text.count(END) != 1:
        raise ValueError(f"expected exactly one {BEGIN} and one {END}")
    head, rest = text.split(BEGIN)
    _, tail = rest.split(END)
    if END in head:
        raise ValueError(f"{END} comes before {BEGIN}")
    return f"{head}{BEGIN}\n{block}\n\n{END}{tail}"  # a blank line ends the last table


def _diff(old: str, new: str, name: str) -> str:
    return "".join(difflib.unified_diff(old.splitlines(True), new.splitlines(True),
                                        f"{name} (on disk)", f"{name} (generated)", n=1))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", type=Path, default=RESULTS, help="directory of *.json")
    ap.add_argument("--readme", type=Path, default=README,
                    help="file with the markers for the headline table")
    ap.add_argument("--page", type=Path, default=PAGE,
                    help="file with the markers for the full report")
    ap.add_argument("--check", action="store_true",
                    help="write nothing; exit 1 if the README block or the page is stale")
    args = ap.parse_args(argv)
    sections = load_sections(args.results)
    if not sections:
        print(f"report.py: no *.json in {args.results}", file=sys.stderr)
        return 2
    files = []  # (path, on disk, generated)
    for path, block in ((args.readme, readme_block(sections)),
                        (args.page, page_block(sections))):
        try:
            old = path.read_text()
            files.append((path, old, replace_block(old, block)))
        except (OSError, ValueError) as exc:
            print(f"report.py: {path}: {exc}", file=sys.stderr)
            return 2
    stale = [(path, old, new) for path, old, new in files if old != new]
    if args.check:
        for path, old, new in stale:
            print(f"report.py --check: {path}'s block is not what benchmarks/report.py "
                  "generates from the results; run `.venv/bin/python benchmarks/report.py`",
                  file=sys.stderr)
            print(_diff(old, new, str(path))[:4000], file=sys.stderr)
        return 1 if stale else 0
    for path, _, new in stale:
        path.write_text(new)
    print(f"wrote the blocks of {args.readme} and {args.page} ({len(sections)} suites)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
