"""Exact segment-to-box distances over many (segment, box) pairs at once, and the boxes
near a region: the numpy half of the guard's prefilter (:mod:`obstacles.guard_prefilter`).

:func:`obstacles.brute_force.segment_box_distance_sq` takes one segment against many
boxes; the guard checks tens of capsules per step (the candidates times the lag fan,
docs/spec/guidance-math.md §13), so :func:`pair_distance_sq` takes one array of pairs
instead: segment ``k`` against box ``k``. Along ``x(t) = p0 + t d``, ``t`` in [0, 1],

    f(t) = dist(x(t), B)**2 = sum_i g_i(t)**2,  g_i = max(lo_i - x_i, 0, x_i - hi_i)

is convex and piecewise quadratic with at most six breakpoints (where ``x_i`` crosses
``lo_i`` or ``hi_i``). On each of the (at most seven) pieces every axis is below,
inside or above its slab, so ``f`` is one quadratic there; its minimiser on the piece
is ``-B / A`` clamped to the piece (``A = sum d_i^2`` over the active axes). The
minimum of ``f`` is the least value of ``f`` at those minimisers, evaluated by the
clamp formula (not the piece's coefficients): exact up to rounding, which the tests
check against a dense sampling and :mod:`obstacles.brute_force` to 1e-9.

:class:`BoxSet` keeps the boxes as six contiguous coordinate arrays; :meth:`BoxSet.near`
returns those meeting a query box, in one vectorized pass (a few tens of microseconds
at 1e4 boxes; capped, so the caller can fall back when a region is too crowded).
"""

from __future__ import annotations

import numpy as np

__all__ = ["BoxSet", "pair_distance_sq", "segments_boxes_min_distance_sq"]


def pair_distance_sq(p0: np.ndarray, p1: np.ndarray, lo: np.ndarray,
                     hi: np.ndarray) -> np.ndarray:
    """Exact squared distance from segment ``p0[k] -> p1[k]`` to box ``[lo[k], hi[k]]``.

    All four arguments are ``(P, 3)``; returns ``(P,)``. A zero-length segment gives the
    point-box distance; a point inside the box gives 0. (Written for few numpy calls:
    the guard calls it on a hundred pairs per step, where a call's overhead is most of
    its cost.)"""
    p0 = np.asarray(p0, dtype=float)
    d = np.asarray(p1, dtype=float) - p0
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    n = len(p0)
    if n == 0:
        return np.zeros(0)
    zero = d == 0.0
    safe = np.where(zero, 1.0, d)
    t = np.empty((n, 8))
    t[:, 0] = 0.0
    t[:, 1] = 1.0
    with np.errstate(over="ignore"):  # a tiny d_i: breakpoints at +-inf, clipped below
        # breakpoints per axis (a zero component has none: parked at t = 0)
        t[:, 2:5] = np.where(zero, 0.0, (lo - p0) / safe)
        t[:, 5:8] = np.where(zero, 0.0, (hi - p0) / safe)
    np.minimum(np.maximum(t, 0.0, out=t), 1.0, out=t)
    t.sort(axis=1)
    ta, tb = t[:, :-1], t[:, 1:]  # the pieces, (P, 7)
    d3, p3, lo3, hi3 = d[:, None, :], p0[:, None, :], lo[:, None, :], hi[:, None, :]
    x = p3 + (0.5 * (ta + tb))[..., None] * d3  # (P, 7, 3): each piece's midpoint
    below = x < lo3
    above = x > hi3
    # on a piece, f = A t^2 + 2 B t + C over the axes outside their slab
    A = ((below | above) * (d3 * d3)).sum(axis=2)
    B = (below * (d3 * (p3 - lo3)) + above * (d3 * (p3 - hi3))).sum(axis=2)
    ts = np.divide(-B, A, out=ta.copy(), where=A > 0.0)  # the piece's vertex (or its start)
    np.minimum(np.maximum(ts, ta, out=ts), tb, out=ts)
    x = p3 + ts[..., None] * d3
    g = np.maximum(np.maximum(lo3 - x, x - hi3), 0.0)
    f = (g * g).sum(axis=2)
    return f.min(axis=1)


def segments_boxes_min_distance_sq(p0: np.ndarray, p1: np.ndarray, reach: np.ndarray,
                                   lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """For each segment ``k`` (``(K, 3)`` ends), the least squared distance to the boxes
    ``lo, hi`` (``(N, 3)``), exact wherever it is at most ``reach[k]``; where it is
    larger the answer is only guaranteed to be ``> reach[k]**2`` (often ``inf``).

    How (three tiers, all ``K x N`` at once): the slab test of the segment against
    each box grown by ``reach[k]`` along every axis (the Minkowski sum with the cube
    of half edge ``reach``, which holds the sum with the ball): a segment that misses
    it is farther than ``reach`` (inf); one that meets the box itself is at distance
    0; only the pairs in between get :func:`pair_distance_sq`. Rounding in the slab
    test is ~1e-16 of the coordinates: callers pass ``reach`` with a margin above
    the radius they decide on (the guard: 2e-6 m)."""
    p0 = np.asarray(p0, dtype=float)
    p1 = np.asarray(p1, dtype=float)
    out = np.full(len(p0), np.inf)
    if len(p0) == 0 or len(lo) == 0:
        return out
    d = p1 - p0
    d = np.where(d == 0.0, 1e-300, d)  # moves the segment by 1e-300 m: no 0 * inf below
    inv = (1.0 / d)[:, None, :]  # (K, 1, 3)
    grow = np.asarray(reach, dtype=float)[:, None, None] * np.abs(inv)
    with np.errstate(over="ignore", invalid="ignore"):
        a = (lo[None] - p0[:, None]) * inv  # (K, N, 3): slab entry / exit parameters
        b = (hi[None] - p0[:, None]) * inv
        t_lo = np.minimum(a, b)
        t_hi = np.maximum(a, b)
        enter = np.maximum(t_lo.max(axis=2), 0.0)
        leave = np.minimum(t_hi.min(axis=2), 1.0)
        enter_w = np.maximum((t_lo - grow).max(axis=2), 0.0)
        leave_w = np.minimum((t_hi + grow).min(axis=2), 1.0)
    near: np.ndarray = enter_w <= leave_w
    inside: np.ndarray = enter <= leave
    hit_any = np.any(inside, axis=1)
    out[hit_any] = 0.0
    k, j = np.nonzero(near & ~inside & ~hit_any[:, None])
    if len(k):
        d2 = pair_distance_sq(p0[k], p1[k], lo[j], hi[j])
        np.minimum.at(out, k, d2)
    return out


class BoxSet:
    """(N, 2, 3) boxes sorted by ``lo_x``, with a region query that scans only the boxes
    whose ``lo_x`` is within the query's x range widened by the widest box (two binary
    searches, then six comparisons on that slice)."""

    def __init__(self, boxes_m: np.ndarray) -> None:
        b = np.asarray(boxes_m, dtype=float).reshape(-1, 2, 3)
        b = b[np.argsort(b[:, 0, 0], kind="stable")]
        self.n = len(b)
        self.lo = np.ascontiguousarray(b[:, 0])
        self.hi = np.ascontiguousarray(b[:, 1])
        self._lo_x = np.ascontiguousarray(self.lo[:, 0])
        self._wide_x = float((self.hi[:, 0] - self.lo[:, 0]).max()) if self.n else 0.0

    def __len__(self) -> int:
        return self.n

    def near(self, q_lo: np.ndarray, q_hi: np.ndarray,
             cap: int) -> tuple[np.ndarray, np.ndarray] | None:
        """``(lo, hi)`` of the boxes meeting the closed box ``[q_lo, q_hi]``; ``None`` when
        more than ``cap`` do (the caller then leaves the region to the exact map)."""
        i0 = int(np.searchsorted(self._lo_x, q_lo[0] - self._wide_x, side="left"))
        i1 = int(np.searchsorted(self._lo_x, q_hi[0], side="right"))
        lo, hi = self.lo[i0:i1], self.hi[i0:i1]
        m = (lo[:, 0] <= q_hi[0]) & (hi[:, 0] >= q_lo[0])
        for i in (1, 2):
            m &= lo[:, i] <= q_hi[i]
            m &= hi[:, i] >= q_lo[i]
        idx = np.flatnonzero(m)
        if len(idx) > cap:
            return None
        return lo[idx], hi[idx]
