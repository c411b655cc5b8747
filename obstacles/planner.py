"""Global planning through the free space of the cell decomposition (issue 15).

The paper (§4) pairs the local obstacle step with a global planner; this is the global
half. :class:`PathPlanner` searches the face graph of
:class:`~obstacles.free_space.FreeSpace` (free cells of the adaptive octree, clearance
``> R`` everywhere, ``R`` = body radius + ``map.safety_margin``) and returns a
:class:`Plan`: a polyline whose every segment is free by :func:`segment_free`, the
guard's own FCL swept-sphere query, or lies inside one free cell.

Search. ``scipy.sparse.csgraph.dijkstra`` from the start cell (C speed), bounded by a
distance ``limit`` (x4 until the goal is settled or the start's component is
exhausted, at most :data:`MAX_DOUBLINGS` times; for an intercept see
:meth:`PathPlanner._first_hit`), then the corridor start -> face-patch centres -> goal
(each leg inside one free cell), shortened greedily with :func:`segment_free` and its
corners rounded with arcs of ``turn_radius_m`` (``v / M``, the M1/M2 limit) where the
arc is free. The search also gives the distance to every cell, which
:meth:`PathPlanner.plan_intercept` needs.

Why Dijkstra and not Lazy Theta* (:mod:`obstacles.plan_theta`, ``method="theta"``,
pure Python over the same graph). ``benchmarks/results/planning.md`` (city maps,
``plan()`` to 100-200 intercept goals, wall ms p50 / p99 on a loaded 2-core machine):
1e4 occupied cells at resolution / 4, Dijkstra 16.5 / 58.5 vs Theta* 30.1 / 387.4;
1e5 at / 4, 53.8 / 178.0 vs 37.4 / 534.6; 1e6 at resolution, 21.1 / 55.8 vs
11.5 / 103.1. Path length Theta* / Dijkstra: median 1.000, range 0.85-1.13 (each wins
some). Theta*'s heuristic settles fewer cells, so its median is sometimes lower, but
its tail is 2-7x Dijkstra's and it gives no distance field; Dijkstra is the default.

Start or goal outside the free space (inside the inflated obstacles): snapped to the
nearest point of a free cell within ``2 R`` (else ``START_BLOCKED`` /
``GOAL_BLOCKED``); the planner never raises on them.

Re-planning: a fresh bounded search per plan, not D* Lite. D* Lite searches from the
goal and repairs after changes, but here the goal (the intercept point) moves on
every re-plan, which restarts it, and a Python D* Lite would settle cells ~50x slower
than csgraph. Measured (``planning.md``, one fresh ``plan_intercept`` per engagement
= one 2 Hz re-plan, the machine about to itself): 1e5 occupied cells at resolution
/ 4, p50 43.1 ms, p99 206 ms; at resolution, 15.2 / 85.1 ms; 1e6 at resolution
20.4 / 791 ms. The issue's p99 <= 50 ms at 1e5 is missed. The tail is the longest
engagements: Dijkstra settles every cell within ~1.5x the path length, which grows
with the density of cells around buildings; a goal-directed search (A* towards the
target samples; csgraph has none, it needs a compiled search) is the next step.
At 2 Hz the budget per re-plan is 500 ms: a worker thread keeps up except in the 1e6
tail.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from obstacles.free_space import FreeSpace
from obstacles.occupancy import OccupancyMap
from obstacles.plan_path import (
    point_at,
    polyline_length,
    project,
    round_corners,
    segment_free,
    shorten,
)
from obstacles.plan_theta import lazy_theta_star

MAX_DOUBLINGS = 12  # of the Dijkstra distance limit in plan()
LIMIT_START = 1.5  # first intercept search limit, x the straight-line bound
LIMIT_GROWTH = 1.5  # of the intercept search limit (a regrown search redoes its work)
INTERCEPT_STEPS = 400  # time samples of the target over the horizon (at most)
INTERCEPT_DT_S = 0.1  # finest time sample (a feasibility window shorter than a sample
# can be missed; the time found is then refined by bisection inside its sample)
REFINE_STEPS = 8  # bisection steps of the intercept time inside one sample
SNAP_FACTOR = 2.0  # snap start / goal within SNAP_FACTOR * R
SNAP_SMALL_H_M = 2.0  # cells up to this half diagonal are found by a k-d tree
METHODS = ("dijkstra", "theta")

__all__ = ["METHODS", "PathPlanner", "Plan", "PlanStatus", "segment_free"]


class PlanStatus(StrEnum):
    OK = "ok"
    NO_PATH = "no path"
    START_BLOCKED = "start blocked"
    GOAL_BLOCKED = "goal blocked"


@dataclass(frozen=True, eq=False)
class Plan:
    """A path over free space (ENU m). ``waypoints_m``: first = start used, last = goal
    used (after snapping); at least 2 when ``status`` is OK, else just the start."""

    status: PlanStatus
    waypoints_m: np.ndarray
    goal_m: np.ndarray
    length_m: float
    t_s: float
    t_go_s: float = math.nan
    expanded: int = 0

    @property
    def ok(self) -> bool:
        return self.status is PlanStatus.OK

    def lookahead_point(self, p_m: np.ndarray, distance_m: float) -> np.ndarray:
        """The point ``distance_m`` further along the path than the path point nearest
        ``p_m`` (clamped to the goal)."""
        s, cum = project(self.waypoints_m, p_m)
        return point_at(self.waypoints_m, cum, s + max(float(distance_m), 0.0))

    def remaining_m(self, p_m: np.ndarray) -> float:
        """Path length from the path point nearest ``p_m`` to the goal."""
        if len(self.waypoints_m) < 2:
            return math.inf if not self.ok else 0.0
        s, cum = project(self.waypoints_m, p_m)
        return float(cum[-1] - s)


class _Reaim:
    """The cheap feasibility test of the intercept time's bisection: the plan to a
    later sample with its last leg re-aimed, from its last waypoint before the goal to
    the target at ``tau`` (one snap and one :func:`segment_free` instead of a search,
    a shortening and a rounding). A re-aimed path is a valid plan (every segment free),
    so a time it finds feasible is feasible; one it refuses may still be feasible by
    another route, and the time found is then later, never infeasible."""

    def __init__(self, planner: PathPlanner, base: Plan, target_at: Callable[[float],
                 np.ndarray], t_s: float, speed_m_s: float) -> None:
        self.planner, self.target_at = planner, target_at
        self.t_s, self.speed_m_s = t_s, speed_m_s
        w = base.waypoints_m
        self.head = w[:-1]
        self.anchor = w[-2]
        self.head_m = polyline_length(self.head)
        self.expanded = base.expanded
        self.used = False

    def __call__(self, tau: float) -> Plan | None:
        b = self.planner.snap(np.asarray(self.target_at(self.t_s + tau), dtype=float))
        if b is None:
            return None
        g = b[1]
        length = self.head_m + float(np.linalg.norm(g - self.anchor))
        if length > self.speed_m_s * tau:
            return None
        pl = self.planner
        if not segment_free(pl.occupancy, self.anchor, g, pl.radius_m):
            return None
        self.used = True
        pts = np.vstack([self.head, g[None]])
        return Plan(PlanStatus.OK, pts, g.copy(), length, self.t_s, length / self.speed_m_s,
                    self.expanded)


def _failed(status: PlanStatus, start: np.ndarray, goal: np.ndarray, t_s: float,
            expanded: int = 0) -> Plan:
    return Plan(status, start.reshape(1, 3).copy(), goal.copy(), math.inf, t_s,
                math.nan, expanded)


class PathPlanner:
    """Plans over ``free`` with the edge check of ``occupancy`` (not thread-safe: one
    planner per thread, as the FCL maps).

    ``radius_m`` must not exceed ``free.radius_m`` (the cells are free for that
    radius); ``turn_radius_m`` 0 keeps the corners; ``method``: ``"dijkstra"`` (default)
    or ``"theta"`` (Lazy Theta*, for the benchmark).
    """

    def __init__(self, free: FreeSpace, occupancy: OccupancyMap, radius_m: float,
                 turn_radius_m: float = 0.0, method: str = "dijkstra") -> None:
        if radius_m > free.radius_m + 1e-12:
            raise ValueError(f"planner radius {radius_m:g} m exceeds the free space's "
                             f"{free.radius_m:g} m")
        if method not in METHODS:
            raise ValueError(f"unknown planner method {method!r} ({', '.join(METHODS)})")
        self.free = free
        self.occupancy = occupancy
        self.radius_m = float(radius_m)
        self.turn_radius_m = max(float(turn_radius_m), 0.0)
        self.method = method
        self._cache: tuple[int, float, np.ndarray, np.ndarray] | None = None
        self._snap: tuple[cKDTree, np.ndarray, np.ndarray] | None = None
        self.last_checks = 0  # segment_free calls of the last plan (benchmark)

    # -- free-space helpers ----------------------------------------------------------
    def snap(self, p_m: Any) -> tuple[int, np.ndarray] | None:
        """(cell, point) of ``p_m`` in free space, or the nearest point of a free cell
        within ``SNAP_FACTOR * R``; None when there is none (or ``p_m`` is not finite)."""
        p = np.asarray(p_m, dtype=float).reshape(3)
        if not np.all(np.isfinite(p)):
            return None
        c = int(self.free.locate(p)[0])
        if c >= 0:
            return c, p.copy()
        fs = self.free
        if not fs.n_cells:
            return None
        reach = SNAP_FACTOR * self.radius_m
        # candidates: small cells by a k-d tree of centres (a box within ``reach`` has
        # its centre within ``reach + h``), the few big ones all
        tree, small, big = self._snap_index()
        idx = np.concatenate([small[tree.query_ball_point(p, reach + SNAP_SMALL_H_M)]
                              if len(small) else np.zeros(0, np.int64), big]).astype(np.int64)
        if not len(idx):
            return None
        g = np.maximum(np.maximum(fs.lo_m[idx] - p, 0.0), p - fs.hi_m[idx])
        d = np.sqrt(np.einsum("ij,ij->i", g, g))
        j = int(np.argmin(d))
        if d[j] > reach:
            return None
        k = int(idx[j])
        eps = 1e-4 * fs.min_cell_m
        q = np.clip(p, fs.lo_m[k] + eps, fs.hi_m[k] - eps)
        return k, q

    def _snap_index(self) -> tuple[cKDTree, np.ndarray, np.ndarray]:
        """(tree of the small cells' centres, their indices, the big cells' indices)."""
        if self._snap is None:
            fs = self.free
            h = 0.5 * np.linalg.norm(fs.hi_m - fs.lo_m, axis=1)
            small = np.flatnonzero(h <= SNAP_SMALL_H_M)
            tree = cKDTree(fs.centres_m[small] if len(small) else np.zeros((1, 3)))
            self._snap = (tree, small, np.flatnonzero(h > SNAP_SMALL_H_M))
        return self._snap

    def _search(self, s: int, limit: float) -> tuple[np.ndarray, np.ndarray]:
        """Distances (from the centre of cell ``s``) and predecessors, within ``limit``."""
        if self._cache is not None and self._cache[0] == s and self._cache[1] >= limit:
            return self._cache[2], self._cache[3]
        # the graph is symmetric: directed=True skips scipy's conversion to csc
        dist, pred = csgraph.dijkstra(self.free.graph, directed=True, indices=s,
                                      return_predecessors=True, limit=limit)
        self._cache = (s, limit, dist, pred)
        return dist, pred

    def _corridor(self, pred: np.ndarray, s: int, g: int, p_s: np.ndarray,
                  p_g: np.ndarray) -> np.ndarray:
        """start -> face-patch centres along the cell chain -> goal."""
        chain = [g]
        while chain[-1] != s:
            chain.append(int(pred[chain[-1]]))
        chain.reverse()
        a, b = np.array(chain[:-1]), np.array(chain[1:])
        fs = self.free
        patches = 0.5 * (np.maximum(fs.lo_m[a], fs.lo_m[b]) + np.minimum(fs.hi_m[a],
                                                                         fs.hi_m[b]))
        return np.vstack([p_s[None], patches, p_g[None]])

    def _finish(self, pts: np.ndarray, t_s: float, expanded: int,
                speed_m_s: float | None = None) -> Plan:
        pts, checks = shorten(pts, self.occupancy, self.radius_m)
        pts = round_corners(pts, self.occupancy, self.radius_m, self.turn_radius_m)
        self.last_checks = checks
        length = polyline_length(pts)
        t_go = length / speed_m_s if speed_m_s else math.nan
        return Plan(PlanStatus.OK, pts, pts[-1].copy(), length, t_s, t_go, expanded)

    # -- planning --------------------------------------------------------------------
    def plan(self, start_m: Any, goal_m: Any, t_s: float = 0.0,
             speed_m_s: float | None = None) -> Plan:
        """The path from ``start_m`` to ``goal_m`` (statuses, never raises on them)."""
        start = np.asarray(start_m, dtype=float).reshape(3)
        goal = np.asarray(goal_m, dtype=float).reshape(3)
        a = self.snap(start)
        if a is None:
            return _failed(PlanStatus.START_BLOCKED, start, goal, t_s)
        b = self.snap(goal)
        if b is None:
            return _failed(PlanStatus.GOAL_BLOCKED, a[1], goal, t_s)
        (s, p_s), (g, p_g) = a, b
        if s == g:
            return self._finish(np.array([p_s, p_g]), t_s, 1, speed_m_s)
        if self.method == "theta":
            pts, expanded = lazy_theta_star(self.free, self.occupancy, self.radius_m,
                                            s, g, p_s, p_g)
            if pts is None:
                return _failed(PlanStatus.NO_PATH, p_s, p_g, t_s, expanded)
            return self._finish(pts, t_s, expanded, speed_m_s)
        limit = 2.0 * float(np.linalg.norm(self.free.centres_m[g] - self.free.centres_m[s]))
        limit += 8.0 * self.free.min_cell_m
        for _ in range(MAX_DOUBLINGS + 1):
            dist, pred = self._search(s, limit)
            if math.isfinite(dist[g]):
                break
            if not self._cut_off(dist):
                break  # the whole component is settled: the goal is not in it
            limit *= 4.0
        if not math.isfinite(dist[g]):
            return _failed(PlanStatus.NO_PATH, p_s, p_g, t_s, int(np.isfinite(dist).sum()))
        return self._finish(self._corridor(pred, s, g, p_s, p_g), t_s,
                            int(np.isfinite(dist).sum()), speed_m_s)

    def _cut_off(self, dist: np.ndarray) -> bool:
        """Did the distance limit stop the search (a settled cell has an unsettled
        neighbour)?"""
        settled = np.isfinite(dist)
        sub = self.free.graph[np.flatnonzero(settled)]
        return bool(np.any(~settled[sub.indices]))

    def plan_intercept(self, start_m: Any, speed_m_s: float,
                       target_at: Callable[[float], np.ndarray], t_s: float,
                       horizon_s: float) -> Plan:
        """Plan to where the target will be: the least time to go ``tau`` in
        ``(0, horizon_s]`` with ``D(target_at(t_s + tau)) <= speed * tau``, ``D`` the
        path length over free space from ``start_m``; else the predicted point at the
        horizon (OK if reachable). ``t_go_s`` = planned length / speed (<= tau).

        How (bounded): ``target_at`` is sampled at most ``INTERCEPT_STEPS`` times; one
        Dijkstra from the start cell gives the cell-centre path length to every sample
        (an upper bound of the planned length; :meth:`_first_hit` bounds its limit);
        the first sample within that bound is feasible, and its path is built (search,
        corridor, shortening, corners). Between the first sample the straight-line
        bound allows and that one, bisection, then ``REFINE_STEPS`` halvings inside the
        last sample, each test the cheap one of :class:`_Reaim` (that path with its
        last leg re-aimed at the earlier target point: a snap and one segment check);
        the time found gets one more full construction, kept when it is shorter. Two
        constructions instead of ~20 (the bisection was three quarters of a plan's time,
        profiled on narrow_gap).
        Feasibility is assumed monotone over that bracket (the vehicle is faster than
        the target); a window narrower than one sample, or one only another route
        reaches, can be missed, and the answer is then a later feasible time, never an
        infeasible one.
        """
        start = np.asarray(start_m, dtype=float).reshape(3)
        a = self.snap(start)
        if a is None or not (speed_m_s > 0 and horizon_s > 0):
            return _failed(PlanStatus.START_BLOCKED, start,
                           np.asarray(target_at(t_s + max(horizon_s, 0.0)), float), t_s)
        s, p_s = a
        n = int(min(INTERCEPT_STEPS, max(2, math.ceil(horizon_s / INTERCEPT_DT_S))))
        taus = np.linspace(horizon_s / n, horizon_s, n)
        q = np.array([np.asarray(target_at(t_s + tau), dtype=float) for tau in taus])
        reach = speed_m_s * taus
        lower = np.linalg.norm(q - p_s, axis=1)
        dist, pred, hi = self._first_hit(s, p_s, q, reach, lower)
        expanded = int(np.isfinite(dist).sum())
        if hi < 0:
            return self._to_point(q[-1], s, p_s, pred, dist, t_s, expanded, speed_m_s)
        cand = np.flatnonzero(lower[:hi] <= reach[:hi])
        lo = int(cand[0]) - 1 if len(cand) else hi - 1

        def feasible(tau: float) -> Plan | None:
            pl = self._to_point(np.asarray(target_at(t_s + tau), float), s, p_s, pred,
                                dist, t_s, expanded, speed_m_s)
            return pl if pl.ok and pl.length_m <= speed_m_s * tau else None

        best = feasible(float(taus[hi]))
        if best is None:  # the shortened path was longer than the bound (cannot happen)
            return self._to_point(q[hi], s, p_s, pred, dist, t_s, expanded, speed_m_s)
        t_hi = float(taus[hi])
        reaim = _Reaim(self, best, target_at, t_s, speed_m_s)
        while hi - lo > 1:  # bisection over the samples, on the re-aimed length
            mid = (lo + hi) // 2
            pl = reaim(float(taus[mid]))
            if pl is None:
                lo = mid
            else:
                hi, best, t_hi = mid, pl, float(taus[mid])
        t_lo = float(taus[lo]) if lo >= 0 else 0.0
        for _ in range(REFINE_STEPS):  # inside the last sample
            mid_t = 0.5 * (t_lo + t_hi)
            pl = reaim(mid_t)
            if pl is None:
                t_lo = mid_t
            else:
                t_hi, best = mid_t, pl
        if reaim.used:  # one full construction to the time found (rounded, shortened)
            full = feasible(t_hi)
            if full is not None and full.length_m <= best.length_m:
                best = full
        return best

    def _first_hit(self, s: int, p_s: np.ndarray, q: np.ndarray, reach: np.ndarray,
                   lower: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
        """The search from cell ``s`` and the first sample whose cell-centre path is
        within reach (-1: none before the horizon).

        The Dijkstra limit starts at ``LIMIT_GROWTH`` times the Euclidean bound of the
        earliest possible sample and grows (x ``LIMIT_GROWTH``, or to the first hit's
        reach) until a hit lies within it or the limit covers ``reach[-1]``: a sample
        with ``D <= reach <= limit`` always has a finite distance, so the first hit found
        within the limit is the first hit.
        """
        full = float(reach[-1]) + 1e-9
        ok = np.flatnonzero(lower <= reach)
        limit = full if not len(ok) else min(full, LIMIT_START * float(lower[ok[0]])
                                             + 32.0 * self.free.min_cell_m)
        while True:
            dist, pred = self._search(s, limit)
            hit = np.flatnonzero(self._upper_bound(q, s, p_s, dist) <= reach)
            if len(hit) and reach[hit[0]] <= limit:
                return dist, pred, int(hit[0])
            if limit >= full:
                return dist, pred, (int(hit[0]) if len(hit) else -1)
            limit = min(full, float(reach[hit[0]]) if len(hit) else LIMIT_GROWTH * limit)

    def _upper_bound(self, q: np.ndarray, s: int, p_s: np.ndarray,
                     dist: np.ndarray) -> np.ndarray:
        """Length of the cell-centre path to each point (>= the planned length)."""
        cells = self.free.locate(q)
        cen = self.free.centres_m
        out = np.full(len(q), math.inf)
        ok = cells >= 0
        c = cells[ok]
        out[ok] = (np.linalg.norm(p_s - cen[s]) + dist[c]
                   + np.linalg.norm(cen[c] - q[ok], axis=1))
        same = cells == s
        out[same] = np.linalg.norm(q[same] - p_s, axis=1)
        return out

    def _to_point(self, goal: np.ndarray, s: int, p_s: np.ndarray, pred: np.ndarray,
                  dist: np.ndarray, t_s: float, expanded: int, speed_m_s: float) -> Plan:
        b = self.snap(goal)
        if b is None:
            return _failed(PlanStatus.GOAL_BLOCKED, p_s, goal, t_s, expanded)
        g, p_g = b
        if g == s:
            return self._finish(np.array([p_s, p_g]), t_s, expanded, speed_m_s)
        if not math.isfinite(dist[g]):
            return self.plan(p_s, p_g, t_s, speed_m_s)  # beyond the bounded search
        return self._finish(self._corridor(pred, s, g, p_s, p_g), t_s, expanded, speed_m_s)
