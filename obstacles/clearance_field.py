"""Exact clearance of many points at once: the distance to the union of occupied cells.

The global planner (issue 15; docs/obstacles.md) needs the clearance -- the distance
from a point to the nearest occupied cell of a
:class:`~obstacles.decomposition.CellDecomposition`, 0 inside one -- at every cell
centre of its free-space octree, i.e. at 1e4-1e7 points per build.
:func:`obstacles.brute_force.clearance_m` is exact but O(N) per point; the FCL maps
answer one point per Python call. :class:`ClearanceField` answers arrays of points,
exactly, in numpy + ``scipy.spatial.cKDTree``.

How. The occupied cells (OctoMap nodes: cubes) are grouped by level; each group gets a
k-d tree of its cube centres, with the group's half diagonal ``h``. For a point ``p``
and a cube of centre ``c``: ``dist(p, cube) >= |p - c| - h`` (the cube lies in the
ball of radius ``h`` around ``c``) and ``dist(p, cube) <= |p - c|``. Per group, the
``K`` nearest centres are queried for all points at once (C speed) and their exact
box distances taken; the cubes not among them are at least ``d_K - h`` away (``d_K``
the K-th centre distance). A point whose best distance so far is ``<= d_K - h`` in
every group is settled; the others (rare: a point next to many fine cells of one
group) get one ball query of radius ``best + h`` per unsettled group, which holds every
cube that can beat ``best``. The answer is exact up to rounding (tests compare it
with brute force, 0 mismatches > 1e-9).

Bounds: queries are processed in chunks of :data:`CHUNK` points, so memory is
``O(CHUNK * K)`` whatever the number of points.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from obstacles.decomposition import CellDecomposition

K_NEAREST = 8  # centres queried per group and point before the (rare) ball query
CHUNK = 65_536  # points per vectorized pass (bounds memory)

__all__ = ["ClearanceField", "box_distance"]


def box_distance(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Distance from points to boxes, elementwise over the leading axes (0 inside)."""
    g = np.maximum(np.maximum(lo - p, 0.0), p - hi)
    return np.sqrt(np.einsum("...i,...i->...", g, g))


class ClearanceField:
    """Exact distance from arrays of points to the union of (N, 2, 3) boxes.

    ``boxes_m``: any boxes; they are grouped by half diagonal (a factor 2 apart), so
    the bound is tight for octree cells (one group per level). ``k_nearest``: centres
    per group queried first (the answer does not depend on it, only the speed).
    """

    def __init__(self, boxes_m: np.ndarray, k_nearest: int = K_NEAREST) -> None:
        boxes = np.asarray(boxes_m, dtype=float).reshape(-1, 2, 3)
        self.k_nearest = max(int(k_nearest), 1)
        self.n_boxes = len(boxes)
        self._groups: list[tuple[cKDTree, np.ndarray, np.ndarray, float]] = []
        if not self.n_boxes:
            return
        half = 0.5 * np.linalg.norm(boxes[:, 1] - boxes[:, 0], axis=1)
        h0 = float(max(half.min(), 1e-12))
        cls = np.floor(np.log2(np.maximum(half / h0, 1.0)) + 1e-9).astype(np.int64)
        for c in np.unique(cls):
            g = boxes[cls == c]
            self._groups.append((cKDTree(0.5 * (g[:, 0] + g[:, 1])), g[:, 0].copy(),
                                 g[:, 1].copy(), float(half[cls == c].max())))

    @classmethod
    def of(cls, decomp: CellDecomposition) -> ClearanceField:
        """The field of a decomposition's occupied cells."""
        return cls(decomp.occupied_boxes_m)

    def distance_m(self, p_m: Any, max_range_m: float = math.inf) -> np.ndarray:
        """(k,) exact clearance of (k, 3) points; ``inf`` beyond ``max_range_m`` (as
        :meth:`obstacles.occupancy.OccupancyMap.clearance_m`) or when there is no box.

        A finite range is much faster far from the boxes: the k-d tree queries stop at
        ``max_range_m + h`` (~10x on the planner's classification queries).
        """
        p = np.asarray(p_m, dtype=float).reshape(-1, 3)
        out = np.full(len(p), math.inf)
        if not self._groups:
            return out
        rng = float(max_range_m)
        for s in range(0, len(p), CHUNK):
            out[s:s + CHUNK] = self._chunk(p[s:s + CHUNK], rng)
        out[out > rng] = math.inf
        return out

    def _chunk(self, p: np.ndarray, rng: float) -> np.ndarray:
        best = np.full(len(p), math.inf)
        bounds: list[np.ndarray] = []
        for tree, lo, hi, h in self._groups:
            k = min(self.k_nearest, tree.n)
            d, idx = tree.query(p, k=k, distance_upper_bound=rng + h + 1e-9)
            d, idx = d.reshape(len(p), k), idx.reshape(len(p), k)
            found = idx < tree.n
            j = np.where(found, idx, 0)
            exact = np.where(found, box_distance(p[:, None, :], lo[j], hi[j]), math.inf)
            np.minimum(best, exact.min(axis=1), out=best)
            # the cubes beyond the k nearest centres are at least d_k - h away; when
            # fewer than k were found, the others are beyond the range
            bounds.append(d[:, -1] - h if k < tree.n else np.full(len(p), math.inf))
        cap = np.minimum(best, rng)
        for (tree, lo, hi, h), bound in zip(self._groups, bounds, strict=True):
            todo = np.flatnonzero(cap > bound)
            if not len(todo):
                continue
            lists = tree.query_ball_point(p[todo], cap[todo] + h + 1e-9)
            counts = np.fromiter((len(x) for x in lists), np.int64, len(lists))
            if not counts.sum():
                continue
            flat = np.concatenate([np.asarray(x, np.int64) for x in lists if len(x)])
            owner = np.repeat(todo, counts)
            dist = box_distance(p[owner], lo[flat], hi[flat])
            np.minimum.at(best, owner, dist)
        return best
