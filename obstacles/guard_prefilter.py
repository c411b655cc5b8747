"""The guard's prefilter: many candidate steps checked at once in numpy, FCL only where
the answer is close (docs/spec/guidance-math.md §13; :mod:`obstacles.avoidance`).

While avoiding, :func:`obstacles.avoidance.guard_step` ranks tens of candidate
velocities and checks them one by one, each by :meth:`Guard.step_is_free`: a ray
capsule and up to six lag-fan capsules, each one ``fcl.collide`` behind several
Python-level numpy calls. Profiled on ``wall_gap`` and ``paper/example4`` the candidate
generation (one :func:`guidance.limits.apply_limits` per candidate), the ranking and
the per-capsule Python overhead cost more than FCL itself. This module does the same
work vectorized over the candidates of one step:

* :func:`fan_capsules` builds every candidate's capsules exactly as
  :meth:`Guard.step_is_free` does (the ray for the step plus ``look`` seconds, capped
  at the detection range; the lag fan with its count ``n``, its inflation and the
  floor test), as arrays;
* :meth:`GuardPrefilter.classify` measures each capsule's exact distance to the
  occupied boxes near the step (:mod:`obstacles.segment_boxes`; the merged boxes of
  the decomposition, whose union is the occupied set the FCL map holds) and answers
  per candidate ``FREE``, ``HIT`` or ``UNSURE``.

A capsule of radius ``rho`` is *surely free* when its distance exceeds
``rho + FCL_SLACK_M + TOL_M`` and *surely hit* when it is below ``rho - TOL_M``;
in between, and wherever a discrete choice of :meth:`Guard.step_is_free` (the fan's
count ``n = ceil(edge / r)``, a floor crossing, the degenerate-fan threshold) is within
rounding of its threshold, the candidate is ``UNSURE`` and the caller asks the exact
scalar path (FCL). Why ``TOL_M = 1e-6`` m is enough: the distances are computed in
float64 from coordinates of at most ~1e4 m (rounding ~1e-11 m); the candidates'
velocities come from :func:`guidance.limits.apply_limits_batch`, which agrees with the
scalar limiter to 1e-12 (``tests/unit/guidance/test_batch_twins.py``), moving a capsule
end by < 1e-10 m over the 30-60 m of a reach; the one branch of the fan that is not
guarded by a mask, the collinearity skip, changes the inflation by at most
``1e-9 |E|`` (< 1e-7 m for ends within 100 m). All are orders below 1e-6 m, so a
surely free capsule is free for the scalar geometry by more than ``FCL_SLACK_M`` (FCL
says free unless its narrow phase errs), and a surely hit one touches (FCL never
answers a false "free"). The guard's decisions are therefore those of the scalar
path, which ``tests/unit/obstacles/test_guard_prefilter.py`` checks step by step.

Bounded cost: the boxes gathered per call are capped (:data:`MAX_BOXES`); above the
cap :meth:`GuardPrefilter.classify` returns ``None`` and the guard checks the scalar
way. Work per call is ``K x M x N`` comparisons (candidates x capsules x boxes).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from obstacles.fcl_map import FCL_SLACK_M
from obstacles.segment_boxes import BoxSet, segments_boxes_min_distance_sq

__all__ = ["FREE", "HIT", "MAX_BOXES", "MAX_FAN", "TOL_M", "UNSURE", "Capsules",
           "GuardPrefilter", "fan_capsules"]

TOL_M = 1e-6  # band around each capsule radius left to FCL (module notes)
MAX_BOXES = 4096  # boxes gathered per call at most; beyond: the scalar path
MAX_FAN = 6  # = obstacles.avoidance._MAX_FAN (capsules of a lag fan at most)
FREE, HIT, UNSURE = 1, -1, 0
_REL = 1e-9  # relative band around a discrete threshold treated as unsure


@dataclass(frozen=True)
class Capsules:
    """The capsules of ``K`` candidates, ``M = MAX_FAN + 1`` slots each: slot 0 the ray,
    slots ``1..n`` the lag fan. ``ends``: ``(K, M, 3)`` relative to the vehicle;
    ``radius``: ``(K, M)``; ``valid``: ``(K, M)``; ``unsure``: ``(K,)`` where a discrete
    choice of the scalar path is within rounding of its threshold."""

    ends: np.ndarray
    radius: np.ndarray
    valid: np.ndarray
    unsure: np.ndarray
    stops: np.ndarray  # (K, 3): where the ray is at T (the fence's check of the ray)


def norm_rows(v: np.ndarray) -> np.ndarray:
    """Row norms of ``(..., 3)``, summed in the order ``np.linalg.norm`` sums a 3-vector."""
    return np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1] + v[..., 2] * v[..., 2])


def _fan_gap(fe: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Per row, the inflation of :meth:`Guard.step_is_free`'s fan over the far-edge
    points ``fe`` (``(K, M, 3)``, the first ``n + 1`` used): the largest
    ``d1 d2 / (d1 + d2)`` over neighbouring rays that are not collinear."""
    ax, ay, az = fe[:, :-1, 0], fe[:, :-1, 1], fe[:, :-1, 2]
    bx, by, bz = fe[:, 1:, 0], fe[:, 1:, 1], fe[:, 1:, 2]
    aa = ax * ax + ay * ay + az * az
    bb = bx * bx + by * by + bz * bz
    ab = ax * bx + ay * by + az * bz
    cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx  # np.cross
    collinear = np.sqrt(cx * cx + cy * cy + cz * cz) <= 1e-9 * np.maximum(
        np.sqrt(aa) * np.sqrt(bb), 1e-12)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = np.where(aa == 0.0, 0.0, np.clip(ab / aa, 0.0, 1.0))  # b onto segment 0-a
        t2 = np.where(bb == 0.0, 0.0, np.clip(ab / bb, 0.0, 1.0))  # a onto segment 0-b
        ex, ey, ez = bx - t1 * ax, by - t1 * ay, bz - t1 * az
        d1 = np.sqrt(ex * ex + ey * ey + ez * ez)
        ex, ey, ez = ax - t2 * bx, ay - t2 * by, az - t2 * bz
        d2 = np.sqrt(ex * ex + ey * ey + ez * ez)
        g = d1 * d2 / (d1 + d2)
    use = ~collinear & (d1 > 0.0) & (d2 > 0.0) & (np.arange(fe.shape[1] - 1) < n[:, None])
    return np.max(np.where(use, g, 0.0), axis=1)


def fan_capsules(V: np.ndarray, v_flown: np.ndarray, T: np.ndarray | float, look: float,
                 r: float, detection_range_m: float, lagged: bool) -> Capsules:
    """What :meth:`obstacles.avoidance.Guard.step_is_free` checks for each row of ``V``
    (``(K, 3)`` setpoint velocities), ``T`` = ``Ts`` + stop time (one, or one per row:
    the stop time depends on the speed), ``look`` = ``ahead_s``."""
    V = np.asarray(V, dtype=float)
    K, M = len(V), MAX_FAN + 1
    T = np.broadcast_to(np.asarray(T, dtype=float), (K,))
    speed = norm_rows(V)
    reach = T + look
    with np.errstate(divide="ignore", invalid="ignore"):
        over = speed * reach > detection_range_m
        reach_k = np.where(over, np.maximum(T, detection_range_m / speed), reach)
    ray = V * reach_k[:, None]
    stops = V * T[:, None]
    if not lagged:
        return Capsules(ray[:, None, :], np.full((K, 1), r), np.ones((K, 1), dtype=bool),
                        np.zeros(K, dtype=bool), stops)
    dv = np.asarray(v_flown, dtype=float)[None, :] - V
    edge = norm_rows(dv) * T
    fan = edge > 1e-9
    q = edge / r
    n = np.minimum(MAX_FAN, np.maximum(1, np.ceil(q))).astype(np.int64)
    rq = np.rint(q)
    # a discrete choice of the scalar path within rounding of its threshold: unsure
    unsure = (np.abs(edge - 1e-9) <= 1e-15) | (
        fan & (rq >= 1) & (rq <= MAX_FAN - 1) & (np.abs(q - rq) <= _REL * np.maximum(q, 1.0)))
    frac = np.arange(M)[None, :] / n[:, None]  # (K, M): the scalar's j / n
    # the points of the far edge
    fe = T[:, None, None] * (V[:, None, :] + frac[..., None] * dv[:, None, :])
    gap = np.where(fan, _fan_gap(fe, n), 0.0)
    fe[:, 0] = ray
    j = np.arange(M)[None, :]
    valid = (j == 0) | ((j <= n[:, None]) & fan[:, None])
    radius = np.where(j == 0, r, (r + gap)[:, None])
    return Capsules(fe, radius, valid, unsure, stops)


class GuardPrefilter:
    """The occupied boxes of a map as a :class:`~obstacles.segment_boxes.BoxSet`, and the
    bulk classification of candidate steps. ``calls`` / ``sure`` / ``unsure`` count
    classified candidates (for the benchmark)."""

    def __init__(self, occupancy: Any, fence_m: Any | None = None,
                 max_boxes: int = MAX_BOXES) -> None:
        decomp = getattr(occupancy, "decomposition", None)
        boxes = (decomp.merged_occupied_boxes_m if decomp is not None
                 else occupancy.occupied_boxes)
        self.boxes = BoxSet(boxes)
        self.max_boxes = int(max_boxes)
        self.floor_m = float(np.asarray(occupancy.bounds_m, dtype=float)[0, 2])
        # the keep-in box (the geofence), ``(2, 3)``; None: none
        self.fence_m = None if fence_m is None else np.asarray(fence_m, dtype=float)
        self.calls = 0
        self.sure = 0
        self.unsure = 0
        self.overflows = 0
        self.last_reach = 0  # candidates the last step's walk got through (cost only)

    def classify(self, p_m: np.ndarray, caps: Capsules) -> np.ndarray | None:
        """``FREE`` / ``HIT`` / ``UNSURE`` per candidate (``(K,)`` int8), or ``None`` when
        more than ``max_boxes`` boxes are near (the caller checks the scalar way)."""
        p = np.asarray(p_m, dtype=float).reshape(3)
        K, M = caps.valid.shape
        self.calls += 1
        sel = caps.valid.reshape(-1)
        e = (p + caps.ends).reshape(-1, 3)[sel]  # the valid capsules' far ends
        rad = caps.radius.reshape(-1)[sel]
        w = rad + (FCL_SLACK_M + 2.0 * TOL_M)
        wmax = float(w.max())
        near = self.boxes.near(np.minimum(e.min(0), p) - wmax, np.maximum(e.max(0), p) + wmax,
                               self.max_boxes)
        if near is None:
            self.overflows += 1
            return None
        d2 = segments_boxes_min_distance_sq(np.broadcast_to(p, e.shape), e, w, *near)
        # per capsule: +1 surely free, -1 surely hit (or below the floor, map.bounds z
        # min, which a vehicle above it never crosses; or a fan end outside the fence,
        # which a vehicle inside it keeps to), 0 in the band left to FCL
        z = e[:, 2] - self.floor_m if p[2] >= self.floor_m else np.full(len(e), np.inf)
        state = np.where(d2 > (rad + FCL_SLACK_M + TOL_M) ** 2, FREE, UNSURE)
        state[(d2 < (rad - TOL_M) ** 2) | (z < -TOL_M)] = HIT
        state[(state == FREE) & (z <= TOL_M)] = UNSURE
        f = self.fence_m
        if f is not None and bool(np.all(p >= f[0]) and np.all(p <= f[1])):
            # the fence holds for the step and its stop: the fan ends, and the ray at T
            # (not at its reach); the fence is a box, so a point is surely in or out
            ends = p + caps.ends.copy()
            ends[:, 0] = p + caps.stops
            pts = ends.reshape(-1, 3)[sel]
            depth = np.minimum(pts - f[0], f[1] - pts).min(axis=1)
            state[depth < -TOL_M] = HIT
            state[(state == FREE) & (depth <= TOL_M)] = UNSURE
        full = np.full(K * M, FREE)  # the empty slots: free
        full[sel] = state
        worst = full.reshape(K, M).min(axis=1)  # any hit -> HIT, all free -> FREE
        worst[caps.unsure] = UNSURE
        n_unsure = int(np.count_nonzero(worst == UNSURE))
        self.unsure += n_unsure
        self.sure += K - n_unsure
        return worst.astype(np.int8)
