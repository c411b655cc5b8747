"""Lazy Theta* over the free-cell graph (Nash, Koenig & Tovey 2010), the any-angle
alternative the benchmark compares with Dijkstra + shortening (benchmarks/bench_planning.py).

Nodes are the free cells of :class:`~obstacles.free_space.FreeSpace`, placed at their
centres (the start and goal cells at the start and goal points). A node is first given
its grand-parent as parent on the assumption that the straight chord is free; when the
node is expanded the chord is checked with :func:`~obstacles.plan_path.segment_free`
(the guard's FCL capsule) and, if blocked, the best expanded neighbour is taken
instead, reached through the centre of the shared face patch (both legs inside free
cells). Pure Python with ``heapq``: bounded by ``max_expansions`` settled nodes.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from obstacles.free_space import FreeSpace
from obstacles.occupancy import OccupancyMap
from obstacles.plan_path import segment_free

__all__ = ["lazy_theta_star"]


def _dist(a: np.ndarray, b: np.ndarray) -> float:
    return math.sqrt(float((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2))


def lazy_theta_star(free: FreeSpace, occupancy: OccupancyMap, radius_m: float,
                    s: int, g: int, p_s: np.ndarray, p_g: np.ndarray,
                    max_expansions: int = 2_000_000) -> tuple[np.ndarray | None, int]:
    """(waypoints from ``p_s`` to ``p_g`` or None when unreachable, nodes expanded)."""
    indptr, indices = free.graph.indptr, free.graph.indices
    cen = free.centres_m

    def pos(n: int) -> np.ndarray:
        return p_s if n == s else (p_g if n == g else cen[n])

    def via_cost(a: int, b: int) -> float:
        f = free.patch_centre(a, b)
        return _dist(pos(a), f) + _dist(f, pos(b))

    gval: dict[int, float] = {s: 0.0}
    parent: dict[int, int] = {s: s}
    via: dict[int, bool] = {s: False}
    closed: set[int] = set()
    heap = [(_dist(p_s, p_g), s)]
    expanded = 0
    while heap and expanded < max_expansions:
        _, n = heapq.heappop(heap)
        if n in closed:
            continue
        pn = parent[n]
        if pn != n and not via[n] and not segment_free(occupancy, pos(pn), pos(n), radius_m):
            best, arg = math.inf, -1  # path 1: the best expanded neighbour, via the patch
            for m in indices[indptr[n]:indptr[n + 1]]:
                m = int(m)
                if m in closed:
                    c = gval[m] + via_cost(m, n)
                    if c < best:
                        best, arg = c, m
            gval[n], parent[n], via[n] = best, arg, True
        closed.add(n)
        expanded += 1
        if n == g:
            break
        anchor = parent[n]  # the optimistic grand-parent, checked when m is expanded
        for m in indices[indptr[n]:indptr[n + 1]]:
            m = int(m)
            if m in closed:
                continue
            c = gval[anchor] + _dist(pos(anchor), pos(m))
            if c < gval.get(m, math.inf):
                gval[m], parent[m], via[m] = c, anchor, False
                heapq.heappush(heap, (c + _dist(pos(m), p_g), m))
    if g not in closed:
        return None, expanded
    pts = [pos(g)]
    n = g
    while n != s:
        pn = parent[n]
        if via[n]:
            pts.append(free.patch_centre(pn, n))
        pts.append(pos(pn))
        n = pn
    return np.array(pts[::-1]), expanded
