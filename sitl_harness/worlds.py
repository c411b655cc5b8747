"""Seeded obstacle worlds: missions for the global planner's tests and benchmark (issue 15).

:func:`random_world` draws one mission of a kind from a seed; :func:`world_family` draws
``n`` of them, the kinds in turn. Each is a plain mapping with exactly the keys of
docs/spec/mission-format.md (``companion.mission.loader.mission_from_raw`` loads it);
this module is pure data and imports no ``companion`` (docs/architecture.md: the harness
imports ``guidance``, ``estimation``, ``obstacles`` only).

The kinds (ENU, z up; the vehicle starts near ``x = 0`` and the target is ahead in +x):

- ``wall_gap``: a wall across the line of sight, filling ``map.bounds`` in y and z, with
  one gap at a random offset off the line of sight: a slot from ground to top or a hole,
  at least 6 m wide (two vehicle diameters + two margins + two cells at R = 1.5, 1 m);
- ``u_trap``: a box-walled pocket (back, sides and roof; the ground is its floor) open
  toward the vehicle, centred on the line of sight, deeper than ``map.detection_range``,
  the target behind its back wall;
- ``maze``: a perfect maze (randomised depth-first search) of 15 m cells with 1 m walls
  from ground to top; the vehicle in one corner cell, the target in the opposite one;
- ``clutter``: spheres and z-cylinders between the two (one sphere on the line of sight
  where it fits), every shape below ``top - 8 m`` and none near the column above the
  start and the target's path, so a way over them always exists.

Every world is checked before it is returned, by exact point distances to the shapes
(:func:`shape_distance`): the vehicle's start and the target's path sampled at every step
over ``max_time`` keep :data:`CLEARANCE_M` from every shape and lie inside the bounds by
``R + 1 m``; the vehicle starts at speed, so its initial run (:func:`initial_run`, as far
as it flies before it can stop) keeps ``R`` + a cell diagonal from every shape; for
``wall_gap`` and ``u_trap`` the segment start -> target at ``t = 0`` passes through a
shape (:func:`segment_hits`: sampled every 0.1 m; a sample inside is a sure hit). A draw
that fails is drawn again from the same generator (at most :data:`MAX_ATTEMPTS` times, so
the draw is bounded and still deterministic). The target flies a circle (``heading:
"h0 + w*t"``), so it stays inside the bounds however long the flight. ``max_time`` is
about 2.5 times the flight an estimated path needs. The map is blank beyond
``map.bounds`` and the guard keeps only to its floor, so each world has a ``geofence``
:data:`FENCE_M` beyond the bounds (action hold): walls that run to a face of the bounds
cannot be passed round outside the map.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sitl_harness.models.target import TargetTrajectory

__all__ = [
    "CLEARANCE_M",
    "KINDS",
    "R_M",
    "forest_trunks",
    "initial_run",
    "random_world",
    "segment_hits",
    "shape_distance",
    "stopping_run_m",
    "target_positions",
    "world_family",
]

KINDS = ("wall_gap", "u_trap", "maze", "clutter")
RADIUS_M = 0.5  # vehicle body
MARGIN_M = 1.0  # map.safety_margin
RESOLUTION_M = 1.0
R_M = RADIUS_M + MARGIN_M  # what the guard and the planner keep clear
# start and target path from every shape: R + 1 m, plus the cell diagonal by which the
# occupied cells can reach beyond a shape (a cell touching a shape is occupied)
CLEARANCE_M = R_M + 1.0 + math.sqrt(3.0) * RESOLUTION_M
INSIDE_M = R_M + 1.0  # start and target path inside the bounds by this much
SAMPLE_TIME_S = 0.05
MAX_ATTEMPTS = 100  # redraws of one world before giving up (never reached by the family)
MAZE_CELL_M = 15
LIMITS = {"M1": 1.0, "M2": 1.2}
FENCE_M = 1.0  # the geofence beyond map.bounds: less than R, so no way round outside


def _r(x: float, nd: int = 2) -> float:
    return round(float(x), nd)


def _box(lo: Any, hi: Any) -> dict[str, Any]:
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    return {"box": {"center": [_r(v) for v in (lo_a + hi_a) / 2],
                    "size": [_r(v) for v in hi_a - lo_a]}}


def shape_distance(obstacles: list[dict[str, Any]], points_m: Any) -> np.ndarray:
    """Exact distance from each of (k, 3) points to the nearest shape of a mission's
    ``obstacles`` list (0 inside or on one; ``inf`` without shapes), m."""
    p = np.asarray(points_m, dtype=float).reshape(-1, 3)
    best = np.full(len(p), math.inf)
    for item in obstacles:
        (kind, s), = item.items()
        c = np.asarray(s["center"], dtype=float)
        if kind == "sphere":
            d = np.linalg.norm(p - c, axis=1) - float(s["radius"])
        elif kind == "box":
            q = np.abs(p - c) - 0.5 * np.asarray(s["size"], dtype=float)
            d = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        else:  # cylinder, axis along z, centre at mid-height
            q_r = np.linalg.norm(p[:, :2] - c[:2], axis=1) - float(s["radius"])
            q_z = np.abs(p[:, 2] - c[2]) - 0.5 * float(s["height"])
            d = np.hypot(np.maximum(q_r, 0.0), np.maximum(q_z, 0.0))
        best = np.minimum(best, np.maximum(d, 0.0))
    return best


def segment_hits(obstacles: list[dict[str, Any]], p0_m: Any, p1_m: Any,
                 step_m: float = 0.1) -> bool:
    """Does the segment ``p0 -> p1`` pass through a shape? Sampled every ``step_m``
    (at most 100,000 samples): a sample inside is a sure hit, so True is never wrong."""
    p0, p1 = np.asarray(p0_m, float), np.asarray(p1_m, float)
    n = min(100_000, max(2, math.ceil(float(np.linalg.norm(p1 - p0)) / step_m) + 1))
    s = np.linspace(0.0, 1.0, n)[:, None]
    return bool(np.any(shape_distance(obstacles, p0 + s * (p1 - p0)) <= 0.0))


def _heading_parts(heading: Any) -> tuple[float, float]:
    """``(h0, w)`` of a heading ``"h0 + w*t"`` / ``"h0 - w*t"`` or a number."""
    if isinstance(heading, int | float):
        return float(heading), 0.0
    h0, sign, rest = str(heading).partition(" + ")
    if not sign:
        h0, sign, rest = str(heading).partition(" - ")
    w = float(rest.removesuffix("*t")) * (-1.0 if sign == " - " else 1.0)
    return float(h0), w


def target_positions(mission: dict[str, Any]) -> np.ndarray:
    """The target's positions at steps ``0..K + 1``, ``K = ceil(max_time / sample_time)``
    (ENU m, the rows the simulator's scenario computes), for a world of this module (a
    level target, heading a number or ``"h0 + w*t"``), by the harness's own
    :class:`TargetTrajectory` (the simulator's model)."""
    tg = mission["target"]
    h0, w = _heading_parts(tg.get("heading", 0.0))
    Ts = float(mission["sample_time"])
    traj = TargetTrajectory(np.asarray(tg["position"], float), float(tg["speed"]), Ts,
                            varpi_fn=lambda k, t: h0 + w * t)
    return traj.positions(math.ceil(float(mission["max_time"]) / Ts - 1e-9) + 1)


def _circle(rng: np.random.Generator, p0: np.ndarray, r_lo: float, r_hi: float,
            v_lo: float, v_hi: float) -> dict[str, Any]:
    """A level target circling at constant speed from ``p0`` (random radius, sense and
    initial heading)."""
    radius = rng.uniform(r_lo, r_hi)
    speed = _r(rng.uniform(v_lo, v_hi), 1)
    w = round(speed / radius * (1 if rng.random() < 0.5 else -1), 4)
    h0 = round(rng.uniform(-math.pi, math.pi), 4)
    heading = f"{h0:.4f} + {w:.4f}*t" if w >= 0 else f"{h0:.4f} - {-w:.4f}*t"
    return {"position": [_r(v) for v in p0], "speed": speed, "flight_path_angle": 0.0,
            "heading": heading}


def _mission(name: str, p_V: Any, speed: float, target: dict[str, Any],
             obstacles: list[dict[str, Any]], bounds: Any, detection_m: float,
             max_time_s: float, heading: float | None = None) -> dict[str, Any]:
    start = {} if heading is None else {"heading": heading, "flight_path_angle": 0.0}
    return {
        "name": name, "frame": "enu", "sample_time": SAMPLE_TIME_S,
        "max_time": float(math.ceil(max_time_s)), "capture_radius": 1.0,
        "vehicles": [{
            "name": "chaser", "position": [_r(v) for v in p_V], "speed": _r(speed, 1),
            **start, "radius": RADIUS_M,
            "limits": {"v_min": 0.5, "v_max": _r(speed, 1), **LIMITS},
            "dynamics": {"time_constant": 0.3, "max_accel": 8.0},
            "guidance": {"law": "parallel"},
        }],
        "target": target,
        "obstacles": obstacles,
        "map": {"resolution": RESOLUTION_M,
                "bounds": [[float(v) for v in bounds[0]], [float(v) for v in bounds[1]]],
                "safety_margin": MARGIN_M, "detection_range": float(detection_m)},
        # the map's volume and FENCE_M more: a way round a wall's end or over its top
        # outside the map (where the map is blank) ends the run with a hold
        "geofence": {"bounds": [[float(v) - FENCE_M for v in bounds[0]],
                                [float(v) + FENCE_M for v in bounds[1]]], "action": "hold"},
    }


def stopping_run_m(speed_m_s: float) -> float:
    """How far a vehicle of these worlds flies before it can stop from ``speed_m_s``:
    the lag (0.3 s) at speed, then braking at 8 m/s^2, plus 2 m."""
    return 0.3 * speed_m_s + speed_m_s**2 / (2 * 8.0) + 2.0


def initial_run(mission: dict[str, Any], n: int = 64) -> np.ndarray:
    """``n`` points from the vehicle's start along its initial velocity (its ``heading``
    / ``flight_path_angle`` if given, else toward the target, as the simulator starts
    it) over :func:`stopping_run_m`: a vehicle already at speed there must not meet a
    shape before it could stop."""
    v = mission["vehicles"][0]
    p_V = np.asarray(v["position"], float)
    d = np.asarray(mission["target"]["position"], float) - p_V
    mu = float(v.get("flight_path_angle", math.atan2(d[2], math.hypot(d[0], d[1]))))
    varpi = float(v.get("heading", math.atan2(d[1], d[0])))
    u = np.array([math.cos(mu) * math.cos(varpi), math.cos(mu) * math.sin(varpi),
                  math.sin(mu)])
    s = np.linspace(0.0, stopping_run_m(abs(float(v["speed"]))), n)[:, None]
    return p_V + s * u


def _check(mission: dict[str, Any], blocked: bool) -> bool:
    """The world's promises (module notes): start and target path clear and inside,
    the initial run clear of the shapes by R + a cell diagonal, and (``blocked``) the
    line of sight through a shape at t = 0."""
    obs = mission["obstacles"]
    p_V = np.asarray(mission["vehicles"][0]["position"], float)
    path = target_positions(mission)
    b = np.asarray(mission["map"]["bounds"], float)
    pts = np.vstack([p_V, path])
    if np.any(pts < b[0] + INSIDE_M) or np.any(pts > b[1] - INSIDE_M):
        return False
    if np.any(shape_distance(obs, pts) < CLEARANCE_M):
        return False
    run = initial_run(mission)
    if np.any(shape_distance(obs, run) < R_M + math.sqrt(3.0) * RESOLUTION_M):
        return False
    return not blocked or segment_hits(obs, p_V, path[0])


def _wall_gap(rng: np.random.Generator) -> tuple[dict[str, Any], float]:
    H, Y = int(rng.integers(18, 27)), 22
    xw, thick = int(rng.integers(25, 41)), int(rng.integers(1, 3))
    z0 = rng.uniform(6.0, H - 6.0)
    width = int(rng.integers(6, 11))
    y_lo = int(rng.integers(1, 10))
    if rng.random() < 0.5:
        y_lo = -y_lo - width
    y_hi = y_lo + width
    x0, x1 = xw, xw + thick
    obstacles = [_box([x0, -Y, 0], [x1, y_lo, H]), _box([x0, y_hi, 0], [x1, Y, H])]
    if rng.random() < 0.5:  # a hole, not a slot
        z_lo = int(rng.integers(3, H - width - 2))
        obstacles.append(_box([x0, y_lo, 0], [x1, y_hi, z_lo]))
        obstacles.append(_box([x0, y_lo, z_lo + width], [x1, y_hi, H]))
    p_G = np.array([x1 + rng.uniform(15, 25), rng.uniform(-5, 5), rng.uniform(6.0, H - 6.0)])
    target = _circle(rng, p_G, 2.0, 6.0, 2.0, 5.0)
    x_hi = math.ceil(p_G[0] + 6.0 + CLEARANCE_M + 2.0)
    speed = rng.uniform(10.0, 14.0)
    path_m = x_hi + 2 * Y + H
    return _mission("wall_gap", [0.0, 0.0, z0], speed, target, obstacles,
                    [[-10, -Y, 0], [x_hi, Y, H]], 30.0, 10 + 2.5 * path_m / speed), speed


def _u_trap(rng: np.random.Generator) -> tuple[dict[str, Any], float]:
    detect = int(rng.integers(20, 29))
    depth = detect + int(rng.integers(5, 13))
    half_w, height = int(rng.integers(6, 11)), int(rng.integers(10, 17))
    xm, t = int(rng.integers(25, 40)), 2
    xb = xm + depth  # the back wall's inner face
    obstacles = [
        _box([xb, -half_w - t, 0], [xb + t, half_w + t, height + t]),  # back
        _box([xm, half_w, 0], [xb + t, half_w + t, height + t]),  # sides
        _box([xm, -half_w - t, 0], [xb + t, -half_w, height + t]),
        _box([xm, -half_w - t, height], [xb + t, half_w + t, height + t]),  # roof
    ]
    z0 = rng.uniform(4.0, height - 4.0)
    p_G = np.array([xb + t + rng.uniform(12, 20), rng.uniform(-3, 3),
                    rng.uniform(5.0, height - 3.0)])
    target = _circle(rng, p_G, 2.0, 5.0, 2.0, 4.0)
    pad = 10
    x_hi = math.ceil(p_G[0] + 5.0 + CLEARANCE_M + 2.0)
    Y, top = half_w + t + pad, height + t + pad
    speed = rng.uniform(10.0, 14.0)
    path_m = x_hi + 2 * Y + top + depth
    return _mission("u_trap", [0.0, 0.0, z0], speed, target, obstacles,
                    [[-10, -Y, 0], [x_hi, Y, top]], detect, 10 + 2.5 * path_m / speed), speed


def _maze_passages(rng: np.random.Generator, nx: int, ny: int) -> set[tuple[int, int, int, int]]:
    """Open walls of a perfect maze of ``nx`` x ``ny`` cells (randomised depth-first
    search from cell (0, 0); each cell is pushed once, so at most ``nx ny`` steps)."""
    seen = {(0, 0)}
    stack = [(0, 0)]
    open_: set[tuple[int, int, int, int]] = set()
    while stack:
        i, j = stack[-1]
        nbrs = [(i + di, j + dj) for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))
                if 0 <= i + di < nx and 0 <= j + dj < ny and (i + di, j + dj) not in seen]
        if not nbrs:
            stack.pop()
            continue
        a, b = nbrs[int(rng.integers(len(nbrs)))]
        open_.add((min(i, a), min(j, b), max(i, a), max(j, b)))
        seen.add((a, b))
        stack.append((a, b))
    return open_


def _maze(rng: np.random.Generator) -> tuple[dict[str, Any], float]:
    nx, ny = int(rng.integers(3, 5)), int(rng.integers(3, 5))
    c, H = MAZE_CELL_M, int(rng.integers(8, 13))
    open_ = _maze_passages(rng, nx, ny)
    X, Y = nx * c + 1, ny * c + 1  # the outer walls lie on the bounds
    obstacles = [_box([0, 0, 0], [1, Y, H]), _box([X - 1, 0, 0], [X, Y, H]),
                 _box([0, 0, 0], [X, 1, H]), _box([0, Y - 1, 0], [X, Y, H])]
    for i in range(1, nx):  # the wall x = i c between cells (i - 1, j) and (i, j)
        for j in range(ny):
            if (i - 1, j, i, j) not in open_:
                obstacles.append(_box([i * c, j * c, 0], [i * c + 1, (j + 1) * c + 1, H]))
    for j in range(1, ny):
        for i in range(nx):
            if (i, j - 1, i, j) not in open_:
                obstacles.append(_box([i * c, j * c, 0], [(i + 1) * c + 1, j * c + 1, H]))
    mid = 0.5 * (c + 1)
    z = H / 2
    p_V = [mid + rng.uniform(-1, 1), mid + rng.uniform(-1, 1), z]
    # the circle (diameter <= 2.4 m) from the goal cell's middle: 4.6 m from its walls
    p_G = np.array([(nx - 1) * c + mid, (ny - 1) * c + mid, z])
    target = _circle(rng, p_G, 1.0, 1.2, 1.0, 2.0)
    speed = rng.uniform(8.0, 12.0)
    path_m = nx * ny * c
    # at speed from the start, the vehicle first flies out of its cell's open side
    heading = 0.0 if (0, 0, 1, 0) in open_ else round(math.pi / 2, 4)
    return _mission("maze", p_V, speed, target, obstacles, [[0, 0, 0], [X, Y, H]], 30.0,
                    10 + 2.5 * path_m / speed, heading=heading), speed


def _clutter_shape(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray,
                   top: float) -> dict[str, Any]:
    if rng.random() < 0.5:
        r = rng.uniform(1.5, 5.0)
        c = rng.uniform(lo, hi)
        c[2] = min(c[2], top - r)
        return {"sphere": {"center": [_r(v) for v in c], "radius": _r(r)}}
    r, h = rng.uniform(1.0, 3.0), rng.uniform(5.0, top)
    c = rng.uniform(lo, hi)
    return {"cylinder": {"center": [_r(c[0]), _r(c[1]), _r(h / 2)], "radius": _r(r),
                         "height": _r(h)}}


def _clutter(rng: np.random.Generator) -> tuple[dict[str, Any], float]:
    L, Y, H = int(rng.integers(50, 81)), int(rng.integers(15, 21)), int(rng.integers(18, 25))
    top = H - 8.0  # every shape below: a free layer of 8 m under the top
    z0 = rng.uniform(5.0, top - 2.0)
    p_V = np.array([0.0, 0.0, z0])
    p_G = np.array([L - 15.0, rng.uniform(-6, 6), rng.uniform(5.0, top - 2.0)])
    target = _circle(rng, p_G, 2.0, 5.0, 2.0, 4.0)
    speed = rng.uniform(10.0, 14.0)
    probe = _mission("clutter", p_V, speed, target, [], [[-10, -Y, 0], [L, Y, H]], 30.0, 60.0)
    path = target_positions(probe)[::10]
    # the columns above the start and the target's path stay clear (a way over
    # everything), and so does the vehicle's initial run (it starts at speed)
    cols = np.concatenate([np.column_stack([np.repeat(pts[:, :2], len(zs), 0),
                                            np.tile(zs, len(pts))])
                           for pts, zs in ((p_V[None], np.arange(z0, H, 1.0)),
                                           *((q[None], np.arange(q[2], H, 1.0)) for q in path))]
                          + [initial_run(probe)])
    mid = 0.5 * (p_V + p_G)
    r_mid = min(4.0, top - mid[2])
    first = [{"sphere": {"center": [_r(v) for v in mid], "radius": _r(r_mid)}}] if (
        r_mid > 1.5) else []
    lo, hi = np.array([8.0, -Y + 3.0, 0.0]), np.array([L - 8.0, Y - 3.0, top])
    want = int(rng.integers(15, 41))
    obstacles: list[dict[str, Any]] = []
    for _ in range(20 * want):  # bounded draws of shapes
        if len(obstacles) >= want:
            break
        shape = first.pop() if first else _clutter_shape(rng, lo, hi, top)
        if float(shape_distance([shape], cols).min()) >= CLEARANCE_M:
            obstacles.append(shape)
    path_m = L + 2 * Y + H
    return _mission("clutter", p_V, speed, target, obstacles, [[-10, -Y, 0], [L, Y, H]],
                    30.0, 10 + 2.5 * path_m / speed), speed


_BUILDERS = {"wall_gap": _wall_gap, "u_trap": _u_trap, "maze": _maze, "clutter": _clutter}


def random_world(seed: int, kind: str) -> dict[str, Any]:
    """One mission of ``kind`` (:data:`KINDS`) drawn from ``seed`` (a numpy Generator
    seeded with ``[seed, index of kind]``): the same seed and kind give the same world.
    Raises ValueError for an unknown kind, RuntimeError if no draw of
    :data:`MAX_ATTEMPTS` keeps the world's promises (module notes)."""
    if kind not in _BUILDERS:
        raise ValueError(f"unknown world kind {kind!r} (one of {', '.join(KINDS)})")
    rng = np.random.default_rng([int(seed), KINDS.index(kind)])
    for _ in range(MAX_ATTEMPTS):
        mission, _speed = _BUILDERS[kind](rng)
        if _check(mission, blocked=kind in ("wall_gap", "u_trap")):
            mission["name"] = f"{kind}_{seed}"
            return mission
    raise RuntimeError(f"no {kind} world kept its promises in {MAX_ATTEMPTS} draws (seed {seed})")


def world_family(n: int = 100, seed: int = 0) -> list[tuple[str, dict[str, Any]]]:
    """``n`` worlds, the kinds in turn (:data:`KINDS`), world ``i`` drawn from seed
    ``1_000_003 * seed + i``: ``(name, mission)`` pairs, names unique."""
    out = []
    for i in range(n):
        kind = KINDS[i % len(KINDS)]
        mission = random_world(1_000_003 * seed + i, kind)
        name = f"{kind}_{i:03d}"
        mission["name"] = name
        out.append((name, mission))
    return out


def forest_trunks(seed: int, n: int, lo_xy: Any, hi_xy: Any, min_spacing_m: float,
                  radius_m: tuple[float, float], height_m: float,
                  keep_out: Any = (), keep_out_m: float = 0.0) -> list[dict[str, Any]]:
    """``n`` z-cylinders from the ground, centres uniform over the rectangle
    ``lo_xy..hi_xy`` and at least ``min_spacing_m`` apart (dart throwing, at most
    ``1000 n`` darts: RuntimeError if they do not fit), none within ``keep_out_m`` + its
    radius of a point of ``keep_out`` ((k, 2) or (k, 3): their xy). Seeded: the
    positions of config/missions/obstacles/forest_fast.yaml."""
    rng = np.random.default_rng(int(seed))
    lo, hi = np.asarray(lo_xy, float), np.asarray(hi_xy, float)
    ko = np.atleast_2d(np.asarray(keep_out, float))[:, :2] if len(keep_out) else np.zeros((0, 2))
    centres: list[np.ndarray] = []
    trunks: list[dict[str, Any]] = []
    for _ in range(1000 * n):
        if len(trunks) >= n:
            break
        c = np.round(rng.uniform(lo, hi), 1)
        r = round(float(rng.uniform(*radius_m)), 2)
        if centres and float(np.min(np.linalg.norm(np.array(centres) - c, axis=1))) < min_spacing_m:
            continue
        if len(ko) and float(np.min(np.linalg.norm(ko - c, axis=1))) < keep_out_m + r:
            continue
        centres.append(c)
        trunks.append({"cylinder": {"center": [float(c[0]), float(c[1]), height_m / 2],
                                    "radius": r, "height": height_m}})
    if len(trunks) < n:
        raise RuntimeError(f"only {len(trunks)} of {n} trunks fit at spacing {min_spacing_m} m")
    return trunks
