"""The free space of the vehicle's centre as an adaptive octree, and its cell graph.

The global planner of issue 15 (docs/obstacles.md) searches the space where the
vehicle's *centre* may be: every point at clearance ``> R`` (``R`` = body radius +
``map.safety_margin``, the guard's ``GuardConfig.radius_m``) from the occupied cells of
a :class:`~obstacles.decomposition.CellDecomposition`. :meth:`FreeSpace.build` cuts it
into axis-aligned free cells and links cells that share a face patch.

Octree. Cubes on a lattice of spacing ``u = min_cell_m`` (a power-of-two fraction of the
map resolution, default ``resolution / 4``), aligned with the decomposition's key grid,
subdivided top down from cubes of ``2**L u``. A cube with centre ``c`` and half diagonal
``h`` is classified with the exact clearance ``d`` (:class:`~obstacles.clearance_field.
ClearanceField`) and ``R' = R +`` :data:`FREE_SLACK_M`:

- ``d(c) - h > R'``: a free leaf (every point of the closed cube has clearance ``> R'``,
  clearance being 1-Lipschitz);
- ``d(c) + h <= R'``: a blocked leaf (dropped);
- else split into 8; at edge ``u``: free iff ``d(c) - h > R'``.

Free leaves are clipped to ``bounds_m`` (the lattice is aligned with them).

Claim: the union of the free leaves equals the union of the *fine free cells* -- the
cubes of edge ``u`` of the lattice, inside the bounds, with ``d(c_f) - h_f > R'``.
Proof. Let a fine cube ``f`` lie in a leaf cube ``L`` (nested dyadic cubes). Per axis
its centre is within ``(s - s_f) / 2`` of ``L``'s, so ``|c_f - c| <= h - h_f`` (cubes:
the half diagonals are ``sqrt(3) s / 2``). If ``L`` is free, ``d(c_f) - h_f >= d(c) -
|c_f - c| - h_f >= d(c) - h > R'``: ``f`` is fine-free. If ``L`` is blocked, ``d(c_f) -
h_f <= d(c) + h - 2 h_f < R'``: ``f`` is not. Fine leaves use the fine rule itself. Every
fine cube of the bounds lies in exactly one leaf, so the free leaves are exactly the
fine free cells, grouped. (``tests/unit/obstacles/test_free_space.py`` checks it on
random fields against a lattice built by brute force.) Why ``/ 4``: a gap of two
vehicle diameters + two margins + two cells (R = 1.5 m, 1 m cells; the closed-cell rule
takes one cell off each side) leaves the centre a 1 m channel, in which two fine cells
of 0.25 m are free; at ``/ 2`` none is. ``FREE_SLACK_M`` keeps every free point more
than the FCL capsule's widening (``obstacles.fcl_map.FCL_SLACK_M``) away, so a segment
inside a free cell is free by the guard's own query too.

Graph. Two free cells are adjacent when they share a face patch of positive area. In
a dyadic octree the smaller face of two touching cubes lies inside the bigger one's,
so each cell probes the point just beyond the centre of each of its 6 faces
(:meth:`FreeSpace.locate`, vectorized); a hit on a cell at least as big is an edge
and the patch is the prober's face. The edge is the path centre A -> patch centre ->
centre B (each leg in one closed free box), weight = the two legs' length. The graph
is a symmetric ``scipy.sparse.csr_matrix``. Its connected components are those of the
6-connected fine free lattice (two face-adjacent fine free cells are in one leaf or in
two leaves sharing a patch).

Point location: per level, the sorted packed cube indices of the leaves and one
``searchsorted`` per level (at most ~20 levels); a point on a face belongs to the cell
above it (``floor``), points outside the bounds to none.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from scipy import sparse

from obstacles.clearance_field import ClearanceField
from obstacles.decomposition import CellDecomposition

FREE_SLACK_M = 1e-5  # > FCL_SLACK_M (1e-6): free cells are free for the FCL capsule too
MAX_ROOTS = 64  # root cubes of the subdivision (coarser roots: more levels)
_BITS = 21  # lattice index bits per axis in a packed code
_SQ3 = math.sqrt(3.0)

__all__ = ["FREE_SLACK_M", "FreeSpace", "fine_lattice_free"]


def _pack(k: np.ndarray) -> np.ndarray:
    k = np.asarray(k, dtype=np.int64)
    return k[:, 0] | (k[:, 1] << _BITS) | (k[:, 2] << (2 * _BITS))


def _lattice(decomp: CellDecomposition, min_cell_m: float | None) -> tuple[float, np.ndarray]:
    """(u, (2, 3) integer bounds in lattice units), validating ``min_cell_m``."""
    r = decomp.resolution_m
    u = r / 4.0 if min_cell_m is None else float(min_cell_m)
    ratio = r / u if u > 0 and math.isfinite(u) else 0.0
    j = round(math.log2(ratio)) if ratio > 0 else -1
    if j < 0 or abs(ratio - 2.0 ** j) > 1e-9 * ratio:
        raise ValueError(f"min_cell must be the map resolution {r:g} m divided by a power "
                         f"of two, got {min_cell_m!r}")
    b = np.rint(decomp.bounds_m / u).astype(np.int64)
    if np.any(b[1] - b[0] >= (1 << _BITS) // 2):
        raise ValueError(f"the workspace is too big for min_cell {u:g} m "
                         f"(at most {(1 << _BITS) // 2} cells per axis)")
    return u, b


def fine_lattice_free(field: ClearanceField, lo_keys: np.ndarray, u: float,
                      radius_m: float) -> np.ndarray:
    """The fine-cell rule: cubes ``[k u, (k + 1) u)`` free iff ``d(c) - h > R'``."""
    c = (np.asarray(lo_keys, dtype=float) + 0.5) * u
    return field.distance_m(c) - 0.5 * _SQ3 * u > radius_m + FREE_SLACK_M


class FreeSpace:
    """Free cells (boxes, clearance ``> radius_m`` everywhere) and their face graph."""

    def __init__(self, keys: np.ndarray, levels: np.ndarray, u: float,
                 bounds_keys: np.ndarray, radius_m: float, build_s: float = 0.0) -> None:
        self.keys = np.asarray(keys, dtype=np.int64).reshape(-1, 3)  # cube lo, lattice units
        self.levels = np.asarray(levels, dtype=np.int64).reshape(-1)
        self.min_cell_m = float(u)
        self.radius_m = float(radius_m)
        self._bk = np.asarray(bounds_keys, dtype=np.int64)
        self.bounds_m = self._bk * self.min_cell_m
        size = (np.int64(1) << self.levels)[:, None]
        self.lo_keys = np.maximum(self.keys, self._bk[0])
        self.hi_keys = np.minimum(self.keys + size, self._bk[1])
        self.lo_m = self.lo_keys * self.min_cell_m
        self.hi_m = self.hi_keys * self.min_cell_m
        self.centres_m = 0.5 * (self.lo_m + self.hi_m)
        self.build_s = build_s
        # aligned to every cube size used (levels < _BITS - 1), and >= 0 one cell outside
        self._origin = ((self._bk[0] - 1) >> (_BITS - 1)) << (_BITS - 1)
        self._codes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for lv in np.unique(self.levels):
            idx = np.flatnonzero(self.levels == lv)
            codes = _pack((self.keys[idx] - self._origin) >> int(lv))
            order = np.argsort(codes)
            self._codes[int(lv)] = (codes[order], idx[order])
        t0 = time.perf_counter()
        self.graph = self._build_graph()
        self.graph_s = time.perf_counter() - t0

    @property
    def n_cells(self) -> int:
        return len(self.levels)

    @property
    def n_edges(self) -> int:
        """Undirected edges."""
        return int(self.graph.nnz // 2)

    @classmethod
    def build(cls, decomp: CellDecomposition, radius_m: float,
              min_cell_m: float | None = None) -> FreeSpace:
        """Subdivide the workspace of ``decomp`` (see the module docstring)."""
        t0 = time.perf_counter()
        if not (math.isfinite(radius_m) and radius_m >= 0):
            raise ValueError(f"radius must be finite and >= 0, got {radius_m!r}")
        u, bk = _lattice(decomp, min_cell_m)
        field = ClearanceField.of(decomp)
        ext = int(np.max(bk[1] - bk[0]))
        top = 0
        while (1 << top) < ext and math.prod(
                -(-int(e) // (1 << top)) for e in (bk[1] - bk[0])) > MAX_ROOTS:
            top += 1
        size = 1 << top
        g0 = np.floor_divide(bk[0], size)
        g1 = -np.floor_divide(-bk[1], size)
        axes = [np.arange(g0[i], g1[i]) * size for i in range(3)]
        lo = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        keys, levels = [], []
        r_free = float(radius_m) + FREE_SLACK_M
        offs = np.array([[(i >> 0) & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)],
                        dtype=np.int64)
        for level in range(top, -1, -1):
            edge = 1 << level
            h = 0.5 * _SQ3 * edge * u
            d = field.distance_m((lo + 0.5 * edge) * u)
            free = d - h > r_free
            keys.append(lo[free])
            levels.append(np.full(int(free.sum()), level, np.int64))
            if level == 0:
                break
            split = ~free & (d + h > r_free)
            half = edge >> 1
            kids = (lo[split][:, None, :] + offs[None] * half).reshape(-1, 3)
            inside = np.all((kids < bk[1]) & (kids + half > bk[0]), axis=1)
            lo = kids[inside]
        return cls(np.concatenate(keys), np.concatenate(levels), u, bk, radius_m,
                   build_s=time.perf_counter() - t0)

    # -- point location ------------------------------------------------------------
    def _locate_lattice(self, q: np.ndarray) -> np.ndarray:
        """Cell index of points given in lattice units (float), -1 outside."""
        out = np.full(len(q), -1, np.int64)
        inside = np.all((q >= self._bk[0]) & (q < self._bk[1]), axis=1)
        if not inside.any():
            return out
        k = np.floor(q[inside]).astype(np.int64) - self._origin
        res = np.full(len(k), -1, np.int64)
        for lv, (codes, idx) in self._codes.items():
            c = _pack(k >> lv)
            j = np.minimum(np.searchsorted(codes, c), len(codes) - 1)
            hit = codes[j] == c
            res[hit] = idx[j[hit]]
        out[inside] = res
        return out

    def locate(self, p_m: Any) -> np.ndarray:
        """(k,) index of the free cell holding each of (k, 3) points, -1 if none."""
        p = np.asarray(p_m, dtype=float).reshape(-1, 3)
        with np.errstate(invalid="ignore"):
            return self._locate_lattice(p / self.min_cell_m)

    def is_free(self, p_m: Any) -> np.ndarray:
        """(k,) whether each point lies in a free cell."""
        return self.locate(p_m) >= 0

    # -- graph ---------------------------------------------------------------------
    def patch_centre(self, a: int, b: int) -> np.ndarray:
        """Centre of the face patch shared by cells ``a`` and ``b`` (their closed boxes'
        intersection), m."""
        lo = np.maximum(self.lo_m[a], self.lo_m[b])
        hi = np.minimum(self.hi_m[a], self.hi_m[b])
        return 0.5 * (lo + hi)

    def _build_graph(self) -> sparse.csr_matrix:
        n = self.n_cells
        lo, hi = self.lo_keys.astype(float), self.hi_keys.astype(float)
        mid = 0.5 * (lo + hi)
        src_l, dst_l, w_l = [], [], []
        cells = np.arange(n)
        for axis in range(3):
            for side in (0, 1):
                face = mid.copy()
                face[:, axis] = hi[:, axis] if side else lo[:, axis]
                probe = face.copy()
                probe[:, axis] += 0.5 if side else -0.5
                other = self._locate_lattice(probe)
                ok = other >= 0
                ok[ok] = (self.levels[other[ok]] > self.levels[ok]) | (
                    (self.levels[other[ok]] == self.levels[ok]) & (other[ok] > cells[ok]))
                a, b = cells[ok], other[ok]
                f = face[ok] * self.min_cell_m
                w = (np.linalg.norm(self.centres_m[a] - f, axis=1)
                     + np.linalg.norm(f - self.centres_m[b], axis=1))
                src_l.append(a)
                dst_l.append(b)
                w_l.append(w)
        src, dst, w = np.concatenate(src_l), np.concatenate(dst_l), np.concatenate(w_l)
        m = sparse.coo_matrix((np.concatenate([w, w]), (np.concatenate([src, dst]),
                                                        np.concatenate([dst, src]))),
                              shape=(n, n))
        return m.tocsr()
