"""Reference answers by brute force over every cell, plain numpy, exact (§4.2, eq 27).

The obstacle step of docs/spec/guidance-math.md §13 must never send a step whose swept volume (the
vehicle's sphere of radius ``r`` moved along the segment ``p0 -> p1``: a capsule)
touches an occupied cell. The capsule touches a closed box ``B`` iff
``dist(segment, B) <= r``. Along the segment ``x(t) = p0 + t d``, ``t`` in [0, 1],

    f(t) = dist(x(t), B)**2 = sum_i g_i(t)**2,  g_i = max(lo_i - x_i, 0, x_i - hi_i)

is convex and piecewise quadratic, with breakpoints where ``x_i(t)`` crosses ``lo_i``
or ``hi_i``. Between consecutive breakpoints each axis is below, inside or above the
slab, so ``f`` is one quadratic whose minimiser is ``-B/A`` clamped to the piece.
:func:`segment_box_distance_sq` evaluates ``f`` (by the clamp formula, not the piece's
coefficients) at the minimiser of every piece and takes the least: the exact minimum
up to rounding, for all boxes at once.

Also: distance from a point to the nearest occupied box (0 inside), and the nearest
free fine-cell centre (:func:`nearest_lattice_point`). :class:`BruteForceMap` wraps
them as an :class:`obstacles.occupancy.OccupancyMap`; it is the baseline of the
benchmark and the oracle of the tests, not a backend for flight (O(N) per query).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from obstacles.cell_map import CellMap
from obstacles.decomposition import CellDecomposition


def segment_box_distance_sq(p0_m: Any, p1_m: Any, boxes_m: np.ndarray) -> np.ndarray:
    """Exact squared distance from segment ``p0 -> p1`` to each (N, 2, 3) box, m^2."""
    p0 = np.asarray(p0_m, dtype=float).reshape(3)
    d = np.asarray(p1_m, dtype=float).reshape(3) - p0
    n = len(boxes_m)
    if n == 0:
        return np.zeros(0)
    if not np.any(d):
        return point_box_distance_sq(p0, boxes_m)
    lo = [np.ascontiguousarray(boxes_m[:, 0, i]) for i in range(3)]
    hi = [np.ascontiguousarray(boxes_m[:, 1, i]) for i in range(3)]
    cols = [np.zeros(n), np.ones(n)]
    with np.errstate(over="ignore"):  # a tiny d_i: breakpoints at +-inf, clipped below
        for i in range(3):
            if d[i] != 0.0:
                cols.append((lo[i] - p0[i]) / d[i])
                cols.append((hi[i] - p0[i]) / d[i])
    t = np.sort(np.clip(np.stack(cols, axis=1), 0.0, 1.0), axis=1)
    ta, tb = t[:, :-1], t[:, 1:]  # the pieces
    tm = 0.5 * (ta + tb)
    A = np.zeros_like(tm)
    B = np.zeros_like(tm)
    for i in range(3):
        if d[i] == 0.0:
            continue  # this axis adds a constant on every piece
        x = p0[i] + tm * d[i]
        below = x < lo[i][:, None]
        above = x > hi[i][:, None]
        active = below | above
        e = np.where(below, lo[i][:, None], hi[i][:, None])
        A += active * (d[i] * d[i])
        B += np.where(active, d[i] * (p0[i] - e), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ts = np.where(A > 0.0, -B / A, ta)
    ts = np.clip(ts, ta, tb)
    f = np.zeros_like(ts)
    for i in range(3):
        x = p0[i] + ts * d[i]
        g = np.maximum(np.maximum(lo[i][:, None] - x, 0.0), x - hi[i][:, None])
        f += g * g
    return np.min(f, axis=1)


def capsule_aabb_candidates(p0_m: Any, p1_m: Any, radius_m: float,
                            boxes_m: np.ndarray) -> np.ndarray:
    """Indices of the boxes meeting the capsule's closed bounding box (a box that misses
    it cannot touch the capsule, which lies inside it: an exact prefilter)."""
    p0 = np.asarray(p0_m, dtype=float).reshape(3)
    p1 = np.asarray(p1_m, dtype=float).reshape(3)
    c_lo = np.minimum(p0, p1) - radius_m
    c_hi = np.maximum(p0, p1) + radius_m
    ok = np.all((boxes_m[:, 0] <= c_hi) & (boxes_m[:, 1] >= c_lo), axis=1)
    return np.flatnonzero(ok)


def point_box_distance_sq(p_m: Any, boxes_m: np.ndarray) -> np.ndarray:
    """Squared distance from a point to each (N, 2, 3) box (0 inside), m^2."""
    p = np.asarray(p_m, dtype=float).reshape(3)
    g = np.maximum(np.maximum(boxes_m[:, 0] - p, 0.0), p - boxes_m[:, 1])
    return np.einsum("ij,ij->i", g, g)


def capsule_hits(p0_m: Any, p1_m: Any, radius_m: float, boxes_m: np.ndarray) -> bool:
    """Does the capsule (segment ``p0 -> p1``, radius ``radius_m``) touch any box?

    Every box is scanned (bounding-box prefilter, then the exact distance)."""
    r = float(radius_m)
    idx = capsule_aabb_candidates(p0_m, p1_m, r, boxes_m)
    if len(idx) == 0:
        return False
    return bool(np.min(segment_box_distance_sq(p0_m, p1_m, boxes_m[idx])) <= r * r)


def clearance_m(p_m: Any, boxes_m: np.ndarray, max_range_m: float = math.inf) -> float:
    """Distance to the nearest box (0 inside); ``inf`` when it is beyond ``max_range_m``."""
    if len(boxes_m) == 0:
        return math.inf
    d = math.sqrt(float(np.min(point_box_distance_sq(p_m, boxes_m))))
    return d if d <= max_range_m else math.inf


def lattice_distance_sq(p_m: Any, boxes_m: np.ndarray,
                        resolution_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Nearest fine-cell centre inside each box (boxes are whole fine cells).

    The centres of a box's fine cells form a product lattice, so the nearest one is
    the per-axis nearest: the cell holding the clamped point. Returns
    ``(distance^2 (N,), centre (N, 3))``.
    """
    p = np.asarray(p_m, dtype=float).reshape(3)
    r = resolution_m
    lo, hi = boxes_m[:, 0], boxes_m[:, 1]
    n = np.maximum(np.rint((hi - lo) / r), 1.0)
    j = np.clip(np.floor((p - lo) / r), 0.0, n - 1.0)
    c = lo + (j + 0.5) * r
    g = c - p
    return np.einsum("ij,ij->i", g, g), c


def nearest_lattice_point(p_m: Any, free_boxes_m: np.ndarray,
                          resolution_m: float) -> np.ndarray | None:
    """Centre of the nearest free fine cell (``None`` when nothing is free)."""
    if len(free_boxes_m) == 0:
        return None
    d2, c = lattice_distance_sq(p_m, free_boxes_m, resolution_m)
    return c[int(np.argmin(d2))].copy()


class BruteForceMap(CellMap):
    """:class:`obstacles.occupancy.OccupancyMap` by brute force over all cells."""

    name = "brute_force"

    def __init__(self, decomp: CellDecomposition) -> None:
        super().__init__(decomp)
        self._free = decomp.free_boxes_m

    def sweep_hits(self, p0_m: Any, p1_m: Any, radius_m: float) -> bool:
        """Non-finite input or a negative radius counts as a hit (as the FCL maps)."""
        if not _finite(p0_m, p1_m, [radius_m]) or radius_m < 0:
            return True
        return capsule_hits(p0_m, p1_m, radius_m, self._occ)

    def clearance_m(self, p_m: Any, max_range_m: float = math.inf) -> float:
        if not _finite(p_m):
            return 0.0
        return clearance_m(p_m, self._occ, max_range_m)

    def nearest_free_cell(self, p_m: Any) -> np.ndarray | None:
        if not _finite(p_m):
            return None
        return nearest_lattice_point(p_m, self._free, self.resolution_m)


def _finite(*arrays: Any) -> bool:
    return all(bool(np.all(np.isfinite(np.asarray(a, dtype=float)))) for a in arrays)
