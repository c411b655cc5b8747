"""Polyline geometry of a plan: the edge check, shortening, corner rounding, projection.

Every segment a planner keeps is free by :func:`segment_free`, the guard's own query
(:meth:`obstacles.occupancy.OccupancyMap.sweep_hits`: the FCL swept sphere, i.e. a
capsule), or lies inside one closed free cell of
:class:`~obstacles.free_space.FreeSpace` (free by construction; the cells keep
``FREE_SLACK_M`` more than the capsule's widening). Shortening and rounding only
replace segments by segments that pass :func:`segment_free`.

Bounds: :func:`shorten` makes at most ``passes * (m - 1)`` checks per pass for ``m``
points (a forward scan from each anchor, stopping at the first blocked chord) and
:func:`round_corners` at most ``ARC_SEGMENTS`` per corner.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from obstacles.occupancy import OccupancyMap

ARC_SEGMENTS = 8  # chords per rounded corner (at most)
MAX_SCAN = 64  # chords tried forward from one anchor (bounds the cost on long paths)

__all__ = ["ARC_SEGMENTS", "nearest_point", "point_at", "polyline_length", "project",
           "round_corners", "segment_free", "shorten"]


def segment_free(occupancy: OccupancyMap, p0: Any, p1: Any, radius_m: float) -> bool:
    """The guard's swept-sphere check: ``not occupancy.sweep_hits(p0, p1, radius_m)``."""
    return not occupancy.sweep_hits(p0, p1, radius_m)


def polyline_length(points: np.ndarray) -> float:
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


def shorten(points: np.ndarray, occupancy: OccupancyMap, radius_m: float,
            passes: int = 2) -> tuple[np.ndarray, int]:
    """Greedy any-angle shortening: from each anchor jump to the furthest point of a
    forward scan whose chord is free (the scan stops at the first blocked chord or after
    :data:`MAX_SCAN`). Returns (points, number of checks)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    checks = 0
    for _ in range(passes):
        if len(pts) <= 2:
            break
        out = [pts[0]]
        i = 0
        while i < len(pts) - 1:
            j = i + 1
            for k in range(i + 2, min(len(pts), i + 2 + MAX_SCAN)):
                checks += 1
                if not segment_free(occupancy, pts[i], pts[k], radius_m):
                    break
                j = k
            out.append(pts[j])
            i = j
        done = len(out) == len(pts)
        pts = np.array(out)
        if done:
            break
    return pts, checks


def _corner_arc(a: np.ndarray, w: np.ndarray, b: np.ndarray,
                radius_m: float) -> np.ndarray | None:
    """Arc points (tangent in, ..., tangent out) rounding the corner a-w-b, or None."""
    la, lb = float(np.linalg.norm(w - a)), float(np.linalg.norm(b - w))
    if la <= 0 or lb <= 0:
        return None
    u1, u2 = (w - a) / la, (b - w) / lb
    theta = math.acos(max(-1.0, min(1.0, float(u1 @ u2))))  # turn angle
    if theta < 1e-3 or theta > math.pi - 1e-3:
        return None
    t = min(radius_m * math.tan(theta / 2), 0.5 * la, 0.5 * lb)
    rho = t / math.tan(theta / 2)
    t1, t2 = w - t * u1, w + t * u2
    bis = u2 - u1
    centre = w + bis / np.linalg.norm(bis) * (rho / math.cos(theta / 2))
    v1, v2 = t1 - centre, t2 - centre
    n = max(2, min(ARC_SEGMENTS, math.ceil(theta / (math.pi / 16))))
    s = np.linspace(0.0, 1.0, n + 1)[:, None]
    sin_t = math.sin(theta)
    arc = (np.sin((1 - s) * theta) * v1 + np.sin(s * theta) * v2) / sin_t  # slerp
    return centre + arc


def round_corners(points: np.ndarray, occupancy: OccupancyMap, radius_m: float,
                  turn_radius_m: float) -> np.ndarray:
    """Replace each corner by an arc of ``turn_radius_m`` (``v / M``: the M1/M2 limit),
    shrunk so that it uses at most half of each adjacent segment, where every chord of
    the arc is free by :func:`segment_free`; otherwise the corner stays."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if turn_radius_m <= 0 or len(pts) <= 2:
        return pts
    out = [pts[0]]
    for i in range(1, len(pts) - 1):
        arc = _corner_arc(pts[i - 1], pts[i], pts[i + 1], turn_radius_m)
        if arc is not None and all(segment_free(occupancy, arc[k], arc[k + 1], radius_m)
                                   for k in range(len(arc) - 1)):
            out.extend(arc)
        else:
            out.append(pts[i])
    out.append(pts[-1])
    return np.array(out)


def project(points: np.ndarray, p_m: Any) -> tuple[float, np.ndarray]:
    """(arc length, cumulative lengths) of the polyline point nearest ``p_m``."""
    s_m, cum, _ = nearest_point(points, p_m)
    return s_m, cum


def nearest_point(points: np.ndarray, p_m: Any) -> tuple[float, np.ndarray, np.ndarray]:
    """(arc length, cumulative lengths, the point) of the polyline point nearest ``p_m``
    (a one-point polyline: that point)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    p = np.asarray(p_m, dtype=float).reshape(3)
    seg = np.diff(pts, axis=0)
    ln = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(ln)])
    if not len(seg):
        return 0.0, cum, pts[0].copy()
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(ln > 0, np.einsum("ij,ij->i", p - pts[:-1], seg) / (ln * ln), 0.0)
    t = np.clip(t, 0.0, 1.0)
    q = pts[:-1] + t[:, None] * seg
    k = int(np.argmin(np.linalg.norm(q - p, axis=1)))
    return float(cum[k] + t[k] * ln[k]), cum, q[k]


def point_at(points: np.ndarray, cum: np.ndarray, s_m: float) -> np.ndarray:
    """The polyline point at arc length ``s_m`` (clamped to the ends)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if s_m <= 0 or len(pts) == 1:
        return pts[0].copy()
    if s_m >= cum[-1]:
        return pts[-1].copy()
    k = int(np.searchsorted(cum, s_m, side="right") - 1)
    k = min(k, len(pts) - 2)
    ln = cum[k + 1] - cum[k]
    t = 0.0 if ln <= 0 else (s_m - cum[k]) / ln
    return pts[k] + t * (pts[k + 1] - pts[k])
