"""Obstacle-map benchmark: the step guard of docs/spec/guidance-math.md §13 vs the number of cells.

Run with ``.venv/bin/python benchmarks/bench_obstacles.py`` (about 2-3 minutes on 2 cores;
``--quick`` for a smoke run).

World. A deterministic "city" at 1 m resolution: blocks of 60 m x 60 m, each holding
one building (axis-aligned box, 10-60 m tall), tower (z-cylinder, 10-80 m) or balloon
(sphere at 15-60 m), in a square of blocks; the workspace is the city + 20 m, 0-100 m
up. The density is the same at every size: a bigger map is a bigger city, so a step
has the same neighbourhood and only the map's size changes. The number of blocks is
calibrated so the decomposition has about 1e3, 1e4, 1e5 and 1e6 occupied cells
(merged cells count once; the occupied fine-cell volume is reported too).

Steps (the guard's workload). Vehicle radius 0.5 m + safety margin 1 m = 1.5 m.

- ``near``: the step of a 40 m/s vehicle at Ts = 0.05 s (2 m, random direction) starting
  at a free point 0.5-8 m from a random occupied cell: the hard case, every query
  reaches FCL;
- ``mission``: the same 2 m steps from uniform random points of the workspace: most
  are far from everything (the fast path's case);
- ``long``: 50 m steps (a fast vehicle or a long horizon) from the ``near`` points.

Structures: ``fcl_octree`` (python-fcl ``OcTree`` built from the OctoMap stream),
``fcl_boxes`` (``fcl.Box`` per cell in a ``DynamicAABBTreeCollisionManager``), each
with the clearance-bound fast path (default) and without it (``exact only``), and the
numpy brute force (fewer queries on big maps). Time per call is the best of
``--repeats`` runs over the query list (``time.perf_counter``), in microseconds. Every
FCL answer on the brute-force subset is compared with brute force (false negatives
must be 0). Also: clearance (``max_range`` = 30 m detection range, and unbounded) and
nearest free cell; build times of the decomposition, the ``.bt`` stream and each map.

Outputs: stdout and ``benchmarks/results/obstacles.md`` (tables),
``benchmarks/results/obstacles.json`` (config, machine, every figure). Mission-level
figures (intercept rate with obstacles, ...) are a later addition: see
:func:`mission_figures`.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import resource
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from machine import machine_info  # benchmarks/machine.py

from obstacles.brute_force import BruteForceMap
from obstacles.decomposition import CellDecomposition, decompose
from obstacles.fcl_map import FclBoxMap, FclOcTreeMap
from obstacles.occupancy import AUTO_BACKEND
from obstacles.octomap_file import bt_data
from obstacles.primitives import Box, Cylinder, Primitive, Sphere

ROOT = Path(__file__).resolve().parent.parent

RESULTS_DIR = Path(__file__).resolve().parent / "results"
RESOLUTION_M = 1.0
BLOCK_M = 60.0
RADIUS_M = 1.5  # vehicle 0.5 m + safety margin 1 m
STEP_M = 2.0  # 40 m/s x 0.05 s
LONG_STEP_M = 50.0
DETECTION_RANGE_M = 30.0
TARGETS = (1_000, 10_000, 100_000, 1_000_000)
STRUCTURES = {  # label -> map factory
    "fcl_octree": FclOcTreeMap,
    "fcl_boxes": FclBoxMap,  # merged boxes (default)
    "fcl_boxes_cells": lambda d: FclBoxMap(d, merge_cells=False),  # one box per cell
}
FCL_NAMES = tuple(STRUCTURES)
GOAL_US = 20.0  # per step check at 1e5 cells (issue)
GOAL_GROWTH = 2.0  # at most 2x from 1e3 to 1e6 cells


def city(n_blocks: int, seed: int = 0) -> tuple[list[Primitive], np.ndarray]:
    """The benchmark world: one obstacle per 60 m block, deterministic."""
    rng = np.random.default_rng(seed)
    side = math.ceil(math.sqrt(n_blocks))
    shapes: list[Primitive] = []
    for i in range(n_blocks):
        bx, by = (i % side) * BLOCK_M, (i // side) * BLOCK_M
        c = np.array([bx + rng.uniform(20, 40), by + rng.uniform(20, 40), 0.0])
        kind = int(rng.integers(3))
        if kind == 0:
            size = np.array([rng.uniform(8, 25), rng.uniform(8, 25), rng.uniform(10, 60)])
            c[2] = size[2] / 2
            shapes.append(Box(c, size))
        elif kind == 1:
            h = rng.uniform(10, 80)
            c[2] = h / 2
            shapes.append(Cylinder(c, rng.uniform(2, 8), h))
        else:
            c[2] = rng.uniform(15, 60)
            shapes.append(Sphere(c, rng.uniform(2, 10)))
    ny = math.ceil(n_blocks / side)
    bounds = np.array([[-20.0, -20.0, 0.0], [side * BLOCK_M + 20, ny * BLOCK_M + 20, 100.0]])
    return shapes, bounds


def calibrated_city(target: int) -> tuple[list[Primitive], np.ndarray, CellDecomposition]:
    """A city whose decomposition has about ``target`` occupied cells."""
    n = max(1, round(target / 1150))
    seed = 0
    for _ in range(20):
        shapes, bounds = city(n, seed)
        d = decompose(shapes, RESOLUTION_M, bounds_m=bounds)
        if abs(d.n_occupied / target - 1) < 0.3:
            break
        if n == 1 and d.n_occupied > target:
            seed += 1  # one block is the smallest city: try another obstacle
            continue
        n = max(1, round(n * target / max(d.n_occupied, 1)))
    return shapes, bounds, d


def make_queries(d: CellDecomposition, n: int, seed: int) -> dict[str, np.ndarray]:
    """(n, 2, 3) step segments of each kind (see the module docstring)."""
    rng = np.random.default_rng(seed)
    occ = d.occupied_boxes_m
    b = d.bounds_m
    near = []
    while len(near) < n:
        k = 4 * (n - len(near))
        box = occ[rng.integers(len(occ), size=k)]
        q = rng.uniform(box[:, 0], box[:, 1])
        u = rng.normal(size=(k, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        ext = 0.5 * np.linalg.norm(box[:, 1] - box[:, 0], axis=1)
        p = q + u * (ext + rng.uniform(0.5, 8.0, k))[:, None]
        ok = np.all((p > b[0]) & (p < b[1]), axis=1) & ~d.occupied_at(p)
        near.extend(p[ok][: n - len(near)])
    near = np.array(near)
    mission = rng.uniform(b[0], b[1], size=(n, 3))
    dirs = rng.normal(size=(3, n, 3))
    dirs /= np.linalg.norm(dirs, axis=2, keepdims=True)
    return {
        "near": np.stack([near, near + STEP_M * dirs[0]], axis=1),
        "mission": np.stack([mission, mission + STEP_M * dirs[1]], axis=1),
        "long": np.stack([near, near + LONG_STEP_M * dirs[2]], axis=1),
    }


def time_calls(fn, args: list[tuple], repeats: int) -> tuple[float, list[Any]]:
    """Best-of-``repeats`` time per call (us) and the answers of the last run."""
    best = math.inf
    out: list[Any] = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = [fn(*a) for a in args]
        best = min(best, time.perf_counter() - t0)
    return best / max(len(args), 1) * 1e6, out


def bench_size(target: int, n_queries: int, n_brute: int, repeats: int,
               seed: int) -> dict[str, Any]:
    t0 = time.perf_counter()
    shapes, bounds, d = calibrated_city(target)
    t_cal = time.perf_counter() - t0
    t0 = time.perf_counter()
    d = decompose(shapes, RESOLUTION_M, bounds_m=bounds)
    t_dec = time.perf_counter() - t0
    t0 = time.perf_counter()
    bt_data(d)
    t_bt = time.perf_counter() - t0
    row: dict[str, Any] = {
        "target_cells": target, "n_shapes": len(shapes), "n_occupied": d.n_occupied,
        "n_free": d.n_free, "n_occupied_fine": d.n_occupied_fine,
        "workspace_m": (d.bounds_m[1] - d.bounds_m[0]).tolist(),
        "build_s": {"decomposition": t_dec, "bt_stream": t_bt, "calibration": t_cal},
        "structures": {},
    }
    queries = make_queries(d, n_queries, seed)
    brute = BruteForceMap(d)
    brute_idx = np.linspace(0, n_queries - 1, min(n_brute, n_queries)).astype(int)
    truth: dict[str, list[bool]] = {}
    res: dict[str, Any] = {}
    for kind, q in queries.items():
        args = [(s[0], s[1], RADIUS_M) for s in q[brute_idx]]
        us, ans = time_calls(brute.sweep_hits, args, 1)
        truth[kind] = ans
        res[kind] = {"us": us, "n": len(args), "hit_rate": float(np.mean(ans))}
    pts = [(s[0],) for s in queries["near"][brute_idx[: max(1, len(brute_idx) // 2)]]]
    res["clearance_30m_us"] = time_calls(
        lambda p: brute.clearance_m(p, DETECTION_RANGE_M), pts, 1)[0]
    res["clearance_inf_us"] = time_calls(brute.clearance_m, pts, 1)[0]
    res["nearest_free_us"] = time_calls(brute.nearest_free_cell, pts, 1)[0]
    row["structures"]["brute_force"] = res
    for label, make in STRUCTURES.items():
        gc.collect()
        t0 = time.perf_counter()
        m = make(d)
        t_build = time.perf_counter() - t0
        res = {"build_s": t_build, "fast_path": {}, "exact_only": {},
               "fcl_boxes": getattr(m, "n_fcl_boxes", None)}
        for mode in ("fast_path", "exact_only"):
            m.fast_path = mode == "fast_path"
            for kind, q in queries.items():
                nq = len(q) if kind != "long" else max(len(q) // 5, 1)
                args = [(s[0], s[1], RADIUS_M) for s in q[:nq]]
                m.fcl_calls = 0
                us, ans = time_calls(m.sweep_hits, args, repeats)
                exact_share = m.fcl_calls / (repeats * len(args))
                sub = [ans[i] for i in brute_idx if i < nq]
                ref = truth[kind][: len(sub)]
                fn = sum(t and not a for t, a in zip(ref, sub, strict=True))
                fp = sum(a and not t for t, a in zip(ref, sub, strict=True))
                res[mode][kind] = {"us": us, "n": len(args), "hit_rate": float(np.mean(ans)),
                                   "reached_fcl": exact_share, "checked": len(sub),
                                   "false_negatives": fn, "false_positives": fp}
            pts = [(s[0],) for s in queries["near"][: max(1, n_queries // 4)]]
            res[mode]["clearance_30m_us"] = time_calls(
                lambda p, m=m: m.clearance_m(p, DETECTION_RANGE_M), pts, repeats)[0]
            res[mode]["clearance_inf_us"] = time_calls(m.clearance_m, pts, repeats)[0]
        m.fast_path = True
        pts = [(s[0],) for s in queries["near"][: max(1, n_queries // 20)]]
        res["nearest_free_us"] = time_calls(m.nearest_free_cell, pts, 1)[0]
        if isinstance(m, FclOcTreeMap):  # fcl.distance on the octree (not used: slow)
            res["fcl_octree_distance_us"] = time_calls(m.fcl_distance_m, pts[:50], 1)[0]
        row["structures"][label] = res
        del m
        gc.collect()
    row["max_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return row


MISSION_FILES = ("paper/example4.yaml", "obstacles/wall_gap.yaml", "obstacles/city_block.yaml",
                 "obstacles/forest.yaml", "obstacles/bt_pillars.yaml")
N_RANDOM_FIELDS = 20


def _fly(mission: Any, oracle_obstacles: bool = True) -> dict[str, Any]:
    """One offline engagement with the guard: figures plus guard time per step;
    ``oracle_obstacles``: t*_obs too (a geodesic field per map: up to 2e7 lattice points,
    one to two minutes on a loaded 2-core machine, not part of the guard timing)."""
    import obstacles.avoidance as avoidance
    from companion.navigation.world import occupancy_for
    from companion.sim.offline import simulate

    occ = occupancy_for(mission)
    times: list[float] = []
    orig = avoidance.guard_step

    def timed(*a: Any, **k: Any) -> Any:
        t0 = time.perf_counter()
        d = orig(*a, **k)
        times.append(time.perf_counter() - t0)
        return d

    avoidance.guard_step = timed
    try:
        res = simulate(mission, occupancy=occ, record=False,
                       oracle_obstacles=oracle_obstacles)
    finally:
        avoidance.guard_step = orig
    run = res.vehicles[0]
    us = np.array(times) * 1e6 if times else np.zeros(1)
    t_obs = run.oracle_obstacles_time_s  # obstacles.geodesic: the oracle around obstacles
    return {"intercepted": run.intercepted, "time_s": run.time_s,
            "oracle_s": run.oracle_time_s, "t_over_oracle": run.time_over_oracle,
            "oracle_obstacles_time_s": t_obs,
            "t_over_oracle_obstacles": (None if run.time_s is None or not t_obs
                                        else run.time_s / t_obs),
            "collisions": run.collisions, "min_clearance_m": run.min_clearance_m,
            "guard_actions": dict(run.guard_actions), "n_occupied": occ.n_occupied,
            "guard_us_p50": float(np.percentile(us, 50)),
            "guard_us_p99": float(np.percentile(us, 99))}


def _random_field_mission(seed: int) -> Any:
    """Random spheres between vehicle and target (as the property test draws them)."""
    import yaml

    from companion.mission.loader import parse_mission_text

    rng = np.random.default_rng(seed)
    obstacles = []
    while len(obstacles) < int(rng.integers(3, 9)):
        c = np.array([rng.uniform(25, 135), rng.uniform(-30, 50), rng.uniform(10, 50)])
        r = float(rng.uniform(2, 9))
        if np.linalg.norm(c - [0, 0, 30]) < r + 8 or abs(c[0] - 160) < r + 15:
            continue
        obstacles.append({"sphere": {"center": c.round(2).tolist(), "radius": round(r, 2)}})
    m = {"name": f"field{seed}", "sample_time": 0.1, "max_time": 90, "capture_radius": 1.0,
         "vehicles": [{"name": "v", "position": [0, 0, 30], "speed": 12, "radius": 0.5,
                       "limits": {"v_min": 0.5, "v_max": 12, "M1": 1.5, "M2": 1.5}}],
         "target": {"position": [160, 20, 30], "speed": 3, "heading": "0.4*sin(0.2*t)"},
         "obstacles": obstacles,
         "map": {"resolution": 1.0, "bounds": [[-40, -80, 0], [240, 120, 80]],
                 "safety_margin": 1.0, "detection_range": 30}}
    return parse_mission_text(yaml.safe_dump(m), f"<field {seed}>")


def mission_figures(report: dict[str, Any]) -> dict[str, Any] | None:
    """The shipped obstacle missions and random sphere fields flown offline with the
    guard: intercept, time / oracle (the oracle ignores obstacles), collisions, minimum
    clearance (body surface to the nearest occupied cell), guard cost per step."""
    from companion.mission.loader import load_mission

    missions = ROOT / "config" / "missions"
    rows = {}
    for rel in MISSION_FILES:
        rows[rel] = _fly(load_mission(missions / rel))
    # the fields' t*_obs is left out: a 2e7-point field for each of them would add most
    # of an hour (the mission table has it)
    fields = [_fly(_random_field_mission(seed), oracle_obstacles=False)
              for seed in range(N_RANDOM_FIELDS)]
    ratios = [f["t_over_oracle"] for f in fields if f["t_over_oracle"] is not None]
    ratios_obs = [f["t_over_oracle_obstacles"] for f in fields
                  if f["t_over_oracle_obstacles"] is not None]
    return {
        "missions": rows,
        "random_fields": {
            "n": len(fields),
            "intercept_rate": sum(f["intercepted"] for f in fields) / len(fields),
            "collisions": sum(f["collisions"] for f in fields),
            "min_clearance_m": min(f["min_clearance_m"] for f in fields),
            "t_over_oracle_median": float(np.median(ratios)) if ratios else None,
            "t_over_oracle_obstacles_median": (float(np.median(ratios_obs)) if ratios_obs
                                               else None),
            "t_over_oracle_obstacles_max": max(ratios_obs) if ratios_obs else None,
            "guard_us_p99_max": max(f["guard_us_p99"] for f in fields),
        },
    }


def choose_backend(sizes: list[dict[str, Any]]) -> dict[str, Any]:
    """The faster correct FCL structure at the size nearest 1e5 cells: the sum of the
    near, mission and long step times (fast path on; long steps matter, the guard
    also checks stopping distances up to the detection range) and of the clearance."""
    row = min(sizes, key=lambda r: abs(math.log10(r["n_occupied"]) - 5))
    cand = {}
    for name in FCL_NAMES:
        wrong = sum(r["structures"][name][mode][kind]["false_negatives"] for r in sizes
                    for mode in ("fast_path", "exact_only") for kind in ("near", "mission", "long"))
        s = row["structures"][name]
        f = s["fast_path"]
        cand[name] = {"near_us": f["near"]["us"], "mission_us": f["mission"]["us"],
                      "long_us": f["long"]["us"], "clearance_us": f["clearance_inf_us"],
                      "false_negatives": wrong}
        cand[name]["score_us"] = (cand[name]["near_us"] + cand[name]["mission_us"]
                                  + cand[name]["long_us"] + cand[name]["clearance_us"])
    ok = {k: v for k, v in cand.items() if v["false_negatives"] == 0}
    best = min(ok, key=lambda k: ok[k]["score_us"]) if ok else None
    return {"at_cells": row["n_occupied"], "candidates": cand, "best": best,
            "module_constant": AUTO_BACKEND, "agrees": best == AUTO_BACKEND}


def goals(sizes: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    row5 = min(sizes, key=lambda r: abs(math.log10(r["n_occupied"]) - 5))
    first, last = sizes[0], sizes[-1]
    for name in FCL_NAMES:
        g: dict[str, Any] = {}
        for mode in ("fast_path", "exact_only"):
            for kind in ("near", "mission"):
                us = row5["structures"][name][mode][kind]["us"]
                growth = (last["structures"][name][mode][kind]["us"]
                          / first["structures"][name][mode][kind]["us"])
                g[f"{mode}/{kind}"] = {
                    "us_at_1e5": us, "meets_20us": us <= GOAL_US,
                    "growth_first_to_last": growth, "meets_2x": growth <= GOAL_GROWTH,
                    "cells_first_last": [first["n_occupied"], last["n_occupied"]]}
        out[name] = g
    return out


def _f(x: Any, spec: str = ".1f") -> str:
    return "-" if x is None else format(x, spec)


def render(report: dict[str, Any]) -> str:
    m = report["machine"]
    c = report["config"]
    lines = ["# Obstacle-map benchmark", ""]
    lines.append(
        f"City at {c['resolution_m']:g} m resolution, one obstacle per {c['block_m']:g} m "
        f"block; steps with radius {c['radius_m']:g} m: `near` = {c['step_m']:g} m steps "
        f"0.5-8 m from an occupied cell, `mission` = {c['step_m']:g} m steps anywhere, "
        f"`long` = {c['long_step_m']:g} m steps from the near points. Times are best of "
        f"{c['repeats']} runs, microseconds per call; brute force on "
        f"{c['n_brute']} queries per kind.")
    lines.append("")
    lines.append(f"Machine: {m['platform']}, Python {m['python']}, numpy {m['numpy']}, "
                 f"python-fcl {m['python_fcl']}, octomap-python {m['octomap_python']}, "
                 f"{m['cpu_count']} CPUs, {m['date']}. Wall time {report['wall_s']:.0f} s.")
    lines.append("")
    lines.append("## Maps and build times")
    lines.append("")
    lines.append("| occupied cells | free cells | occupied fine cells | shapes | workspace (m) | "
                 "decomposition (s) | .bt stream (s) | fcl_octree map (s) | "
                 "fcl_boxes map (s) | merged boxes | fcl_boxes_cells map (s) |")
    lines.append("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in report["sizes"]:
        w = "x".join(f"{v:.0f}" for v in r["workspace_m"])
        b = r["build_s"]
        lines.append(
            f"| {r['n_occupied']} | {r['n_free']} | {r['n_occupied_fine']} | "
            f"{r['n_shapes']} | {w} | {b['decomposition']:.2f} | {b['bt_stream']:.2f} | "
            f"{r['structures']['fcl_octree']['build_s']:.2f} | "
            f"{r['structures']['fcl_boxes']['build_s']:.2f} | "
            f"{r['structures']['fcl_boxes']['fcl_boxes']} | "
            f"{r['structures']['fcl_boxes_cells']['build_s']:.2f} |")
    lines.append("")
    lines.append("Map build times include the clearance-bound grid (fast path), the free-cell "
                 "index and (`fcl_octree`) the merged-box distance manager. `fcl_boxes` holds "
                 "one Python `CollisionObject` per merged box (runs of cells, same union), "
                 "`fcl_boxes_cells` one per cell.")
    lines.append("")
    lines.append("## Step check (sweep_hits), us per call")
    lines.append("")
    lines.append("| occupied cells | structure | near | mission | long | near, exact only | "
                 "mission, exact only | long, exact only | mission steps reaching FCL |")
    lines.append("|---|---|---|---|---|---|---|---|---|")
    for r in report["sizes"]:
        for name in FCL_NAMES:
            s = r["structures"][name]
            f, e = s["fast_path"], s["exact_only"]
            lines.append(
                f"| {r['n_occupied']} | {name} | {f['near']['us']:.1f} | "
                f"{f['mission']['us']:.1f} | {f['long']['us']:.1f} | {e['near']['us']:.1f} | "
                f"{e['mission']['us']:.1f} | {e['long']['us']:.1f} | "
                f"{f['mission']['reached_fcl']:.0%} |")
        s = r["structures"]["brute_force"]
        lines.append(f"| {r['n_occupied']} | brute_force (numpy) | {s['near']['us']:.0f} | "
                     f"{s['mission']['us']:.0f} | {s['long']['us']:.0f} | | | | |")
    lines.append("")
    lines.append("Hit rates (brute force): " + "; ".join(
        f"{r['n_occupied']} cells: near {r['structures']['brute_force']['near']['hit_rate']:.0%}"
        f", mission {r['structures']['brute_force']['mission']['hit_rate']:.0%}, long "
        f"{r['structures']['brute_force']['long']['hit_rate']:.0%}" for r in report["sizes"]))
    lines.append("")
    lines.append("## Agreement with brute force")
    lines.append("")
    lines.append("| occupied cells | structure | mode | steps checked | false negatives | "
                 "false positives |")
    lines.append("|---|---|---|---|---|---|")
    for r in report["sizes"]:
        for name in FCL_NAMES:
            for mode in ("fast_path", "exact_only"):
                s = r["structures"][name][mode]
                n = sum(s[k]["checked"] for k in ("near", "mission", "long"))
                fn = sum(s[k]["false_negatives"] for k in ("near", "mission", "long"))
                fp = sum(s[k]["false_positives"] for k in ("near", "mission", "long"))
                lines.append(f"| {r['n_occupied']} | {name} | {mode} | {n} | {fn} | {fp} |")
    lines.append("")
    lines.append("## Clearance and nearest free cell, us per call (near points)")
    lines.append("")
    lines.append("| occupied cells | structure | clearance (30 m range) | clearance (unbounded) "
                 "| clearance 30 m, exact only | nearest free cell | fcl.distance on OcTree |")
    lines.append("|---|---|---|---|---|---|---|")
    for r in report["sizes"]:
        for name in FCL_NAMES:
            s = r["structures"][name]
            lines.append(
                f"| {r['n_occupied']} | {name} | {s['fast_path']['clearance_30m_us']:.1f} | "
                f"{s['fast_path']['clearance_inf_us']:.1f} | "
                f"{s['exact_only']['clearance_30m_us']:.1f} | {s['nearest_free_us']:.0f} | "
                f"{_f(s.get('fcl_octree_distance_us'), '.0f')} |")
        s = r["structures"]["brute_force"]
        lines.append(f"| {r['n_occupied']} | brute_force (numpy) | {s['clearance_30m_us']:.0f} "
                     f"| {s['clearance_inf_us']:.0f} | | {s['nearest_free_us']:.0f} | |")
    lines.append("")
    lines.append("Clearance: FCL's box-manager `distance` over the merged boxes (`fcl_octree`, "
                 "`fcl_boxes`) or the cells (`fcl_boxes_cells`); the last column is "
                 "python-fcl's own `fcl.distance` on the OcTree, exact but growing with the "
                 "map, hence not used. Nearest free cell: `obstacles.box_index.FreeCellIndex` "
                 "for all.")
    lines.append("")
    lines.append("## Goals")
    lines.append("")
    lines.append(f"Per step check <= {GOAL_US:g} us at 1e5 cells; at most {GOAL_GROWTH:g}x "
                 "growth from the smallest to the largest map.")
    lines.append("")
    lines.append("| structure | mode / steps | us at ~1e5 | <= 20 us | growth | <= 2x |")
    lines.append("|---|---|---|---|---|---|")
    for name, g in report["goals"].items():
        for key, v in g.items():
            lines.append(f"| {name} | {key} | {v['us_at_1e5']:.1f} | "
                         f"{'yes' if v['meets_20us'] else 'no'} | "
                         f"{v['growth_first_to_last']:.2f}x | "
                         f"{'yes' if v['meets_2x'] else 'no'} |")
    lines.append("")
    ch = report["backend_choice"]
    scores = ", ".join(f"{k} {v['score_us']:.0f} us" for k, v in ch["candidates"].items())
    lines.append(f"**Backend for `build_map(backend=\"auto\")`**: measured best "
                 f"`{ch['best']}` at {ch['at_cells']} cells (fast path; near + mission + long "
                 f"step + clearance: {scores}); `obstacles.occupancy.AUTO_BACKEND` = "
                 f"`{ch['module_constant']}` -> "
                 f"{'agrees' if ch['agrees'] else 'DISAGREES: update the constant'}.")
    lines.append("")
    lines.append("## Mission-level figures")
    lines.append("")
    mf = report.get("mission_figures")
    if mf:
        lines.append("Offline simulator with the guard (fcl_octree map). t* is the oracle "
                     "without obstacles, t*_obs the oracle around them (geodesic distance "
                     "over free space, `oracle_obstacles_time_s`, docs/spec/cli.md); "
                     "clearance is body surface to the nearest occupied "
                     "cell (the safety margin is what the guard keeps).")
        lines.append("")
        lines.append("| mission | cells | intercepted | time (s) | t / t* | t*_obs (s) | "
                     "t / t*_obs | collisions | "
                     "min clearance (m) | guard steps (avoid / brake / trapped) | "
                     "guard p50 / p99 (us) |")
        lines.append("|---|---|---|---|---|---|---|---|---|---|---|")
        for name, r in mf["missions"].items():
            ga = r["guard_actions"]
            ratio = r["t_over_oracle"]
            t_obs, ratio_obs = r.get("oracle_obstacles_time_s"), r.get("t_over_oracle_obstacles")
            lines.append(
                f"| {name} | {r['n_occupied']} | {'yes' if r['intercepted'] else 'no'} | "
                f"{r['time_s'] if r['time_s'] is None else round(r['time_s'], 2)} | "
                f"{'-' if ratio is None else round(ratio, 3)} | "
                f"{'-' if t_obs is None else round(t_obs, 2)} | "
                f"{'-' if ratio_obs is None else round(ratio_obs, 3)} | "
                f"{r['collisions']} | {r['min_clearance_m']:.3f} | "
                f"{ga.get('avoid', 0)} / {ga.get('brake', 0)} / {ga.get('trapped', 0)} | "
                f"{r['guard_us_p50']:.0f} / {r['guard_us_p99']:.0f} |")
        rf = mf["random_fields"]
        lines.append("")
        lines.append(f"Random sphere fields ({rf['n']}, 3-8 spheres of 2-9 m between vehicle "
                     f"and target): intercept rate {rf['intercept_rate']:.0%}, collisions "
                     f"{rf['collisions']}, minimum clearance {rf['min_clearance_m']:.3f} m, "
                     f"median t / t* {rf['t_over_oracle_median']:.3f}, t / t*_obs median "
                     f"{_f(rf.get('t_over_oracle_obstacles_median'), '.3f')} and worst "
                     f"{_f(rf.get('t_over_oracle_obstacles_max'), '.3f')}, worst guard p99 "
                     f"{rf['guard_us_p99_max']:.0f} us.")
    else:
        lines.append("Not measured yet: `mission_figures()` in "
                     "`benchmarks/bench_obstacles.py` is the hook (intercept rate and time "
                     "over oracle with obstacles, steps refused by the guard).")
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--queries", type=int, default=4000,
                    help="steps per kind for the FCL structures (default 4000; long: 1/5)")
    ap.add_argument("--brute", type=int, default=200,
                    help="steps per kind for brute force (default 200; 40 at 1e6)")
    ap.add_argument("--repeats", type=int, default=3, help="timing repeats (best of)")
    ap.add_argument("--sizes", type=str, default=",".join(str(t) for t in TARGETS),
                    help="target occupied-cell counts, comma separated")
    ap.add_argument("--quick", action="store_true", help="small smoke run")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=RESULTS_DIR, help="results directory")
    args = ap.parse_args(argv)
    targets = [int(float(s)) for s in args.sizes.split(",")]
    if args.quick:
        targets, args.queries, args.brute, args.repeats = targets[:2], 500, 50, 1

    t_start = time.perf_counter()
    sizes = []
    for target in targets:
        n_brute = args.brute if target < 500_000 else max(args.brute // 5, 10)
        row = bench_size(target, args.queries, n_brute, args.repeats, args.seed)
        sizes.append(row)
        s = row["structures"]
        print(f"{row['n_occupied']:>8} cells: octree near "
              f"{s['fcl_octree']['fast_path']['near']['us']:.1f} us, boxes near "
              f"{s['fcl_boxes']['fast_path']['near']['us']:.1f} us, "
              f"brute near {s['brute_force']['near']['us']:.0f} us "
              f"({time.perf_counter() - t_start:.0f} s)", file=sys.stderr)
    report: dict[str, Any] = {
        "suite": "obstacles",
        "machine": machine_info("python-fcl", "octomap-python", "scipy"),
        "config": {"resolution_m": RESOLUTION_M, "block_m": BLOCK_M, "radius_m": RADIUS_M,
                   "step_m": STEP_M, "long_step_m": LONG_STEP_M,
                   "detection_range_m": DETECTION_RANGE_M, "queries": args.queries,
                   "n_brute": args.brute, "repeats": args.repeats, "targets": targets,
                   "seed": args.seed},
        "sizes": sizes,
    }
    report["goals"] = goals(sizes)
    report["backend_choice"] = choose_backend(sizes)
    report["mission_figures"] = mission_figures(report)
    report["wall_s"] = time.perf_counter() - t_start
    md = render(report)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "obstacles.json").write_text(json.dumps(report, indent=2, allow_nan=False)
                                             + "\n")
    (args.out / "obstacles.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
