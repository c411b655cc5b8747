"""The lattice of the geodesic field and its free mask (docs/spec/cli.md, oracle_obstacles_time_s).

:mod:`obstacles.geodesic` marches a distance front over a uniform lattice of points; this
module chooses the lattice and says which of its nodes the vehicle's *centre* may occupy.

Spacing. ``resolution / 2`` by default. The lattice is bounded to ``max_points`` nodes
(default :data:`MAX_POINTS` = 2e7: 80 MB of float32 distances and about a minute of
marching on the benchmark machine) by growing the spacing 2 % at a time until it fits;
:class:`Lattice` keeps the spacing asked for and the one used (``coarsened``).

Extent. The workspace (``decomp.bounds_m``, the mapped volume), floor included: the
shortest paths are those of the vehicle's centre *inside* it. The map is blank beyond
it, the planner (:mod:`obstacles.free_space`) plans inside it, and the missions whose
walls run from a face of it keep the vehicle in by a geofence; a path round the outside
of a wall that touches a face is not counted (the field is then the one of a vehicle
kept inside). The floor is also the ground the guard never lets the vehicle dive under
(:mod:`obstacles.avoidance`). Points beyond the workspace are reached straight on from
its faces (:meth:`obstacles.geodesic.GeodesicField.distance_m`). A start outside the
workspace grows the box to hold it (the space out there is free).

Free mask: exact clearance, conservative threshold (towards a *lower* bound). A node is
blocked when its exact Euclidean distance to the closed occupied cells is
``<= R - delta``, ``delta = h sqrt(3)`` (the lattice cell's diagonal), not ``<= R``:
every point a path of the centre crosses (clearance > R) lies in a lattice cell whose
eight corners are within ``h sqrt(3)`` of it, so all free; the cells a flyable path
crosses are joined through shared corners, so the marching can never miss a gap the
vehicle can pass, and the marched shortest path hugs obstacles at clearance about
``R - delta`` instead of ``R``, which pays for the marching's own error around corners
(measured in tests/unit/obstacles/test_geodesic.py). The clearance is exact: each merged
occupied box (:func:`obstacles.decomposition.merge_key_boxes`) marks the nodes of its
bounding box grown by the threshold whose per-axis gaps ``g`` to it have
``|g| <= R - delta``; blocks of at most :data:`BLOCK_POINTS` nodes at a time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from obstacles.decomposition import CellDecomposition

__all__ = ["BLOCK_POINTS", "MAX_POINTS", "Lattice", "blocked_mask", "choose_lattice"]

MAX_POINTS = 20_000_000  # nodes of the lattice at most (float32 distances: 80 MB)
BLOCK_POINTS = 4_000_000  # nodes one box marks at a time (bounds the temporary arrays)
_MAX_COARSEN = 2_000  # 2 % steps at most (1.02**2000 > 1e17: every lattice fits before)


@dataclass(frozen=True)
class Lattice:
    """Nodes ``origin_m + i * spacing_m`` for ``0 <= i < shape`` (per axis)."""

    origin_m: np.ndarray  # (3,)
    spacing_m: float
    requested_spacing_m: float
    shape: tuple[int, int, int]
    radius_m: float
    inflation_m: float  # delta: a node is free when its clearance is > radius_m - delta

    @property
    def n_points(self) -> int:
        return int(np.prod(self.shape))

    @property
    def coarsened(self) -> bool:
        """True when the node bound made the spacing coarser than asked."""
        return self.spacing_m > self.requested_spacing_m * (1 + 1e-12)

    @property
    def hi_m(self) -> np.ndarray:
        return self.origin_m + (np.asarray(self.shape) - 1) * self.spacing_m

    def axes_m(self) -> list[np.ndarray]:
        return [self.origin_m[a] + np.arange(self.shape[a]) * self.spacing_m for a in range(3)]


def _layout(bounds_m: np.ndarray, h: float) -> tuple[np.ndarray, tuple[int, int, int]]:
    lo, hi = bounds_m[0], bounds_m[1]
    n = np.ceil((hi - lo) / h - 1e-9).astype(np.int64) + 1
    return lo, (int(n[0]), int(n[1]), int(n[2]))


def choose_lattice(decomp: CellDecomposition, radius_m: float,
                   spacing_m: float | None = None,
                   max_points: int = MAX_POINTS, include_m: Any = None) -> Lattice:
    """The lattice for ``decomp`` and centre clearance ``radius_m`` (see the module doc);
    ``include_m``: a point the lattice must hold too (the start: a vehicle starting
    outside the mapped workspace, as paper/example4's, which is free out there)."""
    req = decomp.resolution_m / 2 if spacing_m is None else float(spacing_m)
    if not (math.isfinite(req) and req > 0):
        raise ValueError(f"geodesic lattice spacing must be > 0, got {spacing_m!r}")
    if not (math.isfinite(radius_m) and radius_m >= 0):
        raise ValueError(f"geodesic clearance radius must be >= 0, got {radius_m!r}")
    if max_points < 8:
        raise ValueError(f"geodesic lattice needs max_points >= 8, got {max_points}")
    b = decomp.bounds_m.copy()
    if include_m is not None:
        p = np.asarray(include_m, dtype=float).reshape(3)
        b = np.stack([np.minimum(b[0], p), np.maximum(b[1], p)])
    h = req
    for _ in range(_MAX_COARSEN):
        lo, shape = _layout(b, h)
        if int(np.prod(shape)) <= max_points:
            break
        h *= 1.02
    else:  # pragma: no cover - see _MAX_COARSEN
        raise ValueError(f"no lattice of at most {max_points} points")
    return Lattice(lo, h, req, shape, float(radius_m), h * math.sqrt(3.0))


def _axis_gap2(axis_m: np.ndarray, lo: float, hi: float) -> np.ndarray:
    g = np.maximum(np.maximum(lo - axis_m, axis_m - hi), 0.0)
    return g * g


def blocked_mask(decomp: CellDecomposition, lat: Lattice) -> np.ndarray:
    """``(shape)`` bool: nodes whose exact clearance is ``<= radius - inflation``.

    One pass over the merged occupied boxes; each marks the nodes of its bounding box
    grown by the threshold, in x-slabs of at most :data:`BLOCK_POINTS` nodes.
    """
    thr = lat.radius_m - lat.inflation_m
    out = np.zeros(lat.shape, dtype=bool)
    if thr < 0 or decomp.n_occupied == 0:  # clearance >= 0 > thr: nothing is blocked
        return out
    h, o, n = lat.spacing_m, lat.origin_m, np.asarray(lat.shape)
    ax = lat.axes_m()
    boxes = decomp.merged_occupied_boxes_m
    i_lo = np.clip(np.ceil((boxes[:, 0] - thr - o) / h - 1e-9).astype(np.int64), 0, n)
    i_hi = np.clip(np.floor((boxes[:, 1] + thr - o) / h + 1e-9).astype(np.int64) + 1, 0, n)
    thr2 = thr * thr * (1 + 1e-12)
    for box, a, b in zip(boxes, i_lo.tolist(), i_hi.tolist(), strict=True):
        if a[0] >= b[0] or a[1] >= b[1] or a[2] >= b[2]:
            continue
        gy = _axis_gap2(ax[1][a[1]:b[1]], box[0, 1], box[1, 1])
        gz = _axis_gap2(ax[2][a[2]:b[2]], box[0, 2], box[1, 2])
        gyz = gy[:, None] + gz[None, :]
        rows = max(1, BLOCK_POINTS // gyz.size)
        for x0 in range(a[0], b[0], rows):
            x1 = min(b[0], x0 + rows)
            gx = _axis_gap2(ax[0][x0:x1], box[0, 0], box[1, 0])
            out[x0:x1, a[1]:b[1], a[2]:b[2]] |= (gx[:, None, None] + gyz[None]) <= thr2
    return out
