"""The free space of the vehicle's centre as an adaptive octree, and its cell graph.

The global planner of issue 15 (docs/obstacles.md) searches the space where the
vehicle's *centre* may be: every point at clearance ``> R`` (``R`` = body radius +
``map.safety_margin``, the guard's ``GuardConfig.radius_m``) from the occupied cells of
a :class:`~obstacles.decomposition.CellDecomposition`. :meth:`FreeSpace.build` cuts it
into axis-aligned free cells and links cells that share a face patch.

Octree. Cubes on a lattice of spacing ``u = min_cell_m`` (a power-of-two fraction of the
map resolution, default ``resolution / 4``), aligned with the decomposition's key grid,
subdivided top down from cubes of ``2**L u``. A cube with centre ``c`` and half diagonal
``h`` is classified with the exact clearance ``d`` (the least distance to the merged
occupied boxes, :attr:`CellDecomposition.merged_occupied_boxes_m`, whose union is the
occupied set) and ``R' = R +`` :data:`FREE_SLACK_M`:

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

Cost. The classification keeps (cube, box) pairs with ``dist(c, box) <= R' + h``; a
child's centre is within ``h - h_child`` of its parent's, so its pairs are among its
parent's (exact pruning, the scheme of :mod:`obstacles.decomposition`). This is ~10x
faster than k-d tree queries per cube (:class:`~obstacles.clearance_field.
ClearanceField`, kept as the exact tested point query), see
``benchmarks/results/planning.md`` for the build times.

Graph. Two free cells are adjacent when they share a face patch of positive area. In
a dyadic octree the smaller face of two touching cubes lies inside the bigger one's,
so each cube probes the point just beyond the centre of each of its 6 faces
(:meth:`FreeSpace.locate`, vectorized); a hit on a cube at least as big is a pair.
Then runs of equal cubes are joined into the graph's cells (boxes, at most
:data:`MERGE_CAP` lattice units long, so a cell's centre stays near its faces): the
octree is finest in a thin band around the inflated obstacles and the runs make the
graph ~10x smaller there. A cell pair inherits its cubes' adjacency; the edge is the
path centre A -> centre of the shared patch (the closed boxes' intersection) ->
centre B, each leg in one closed free box, weight = the two legs' length. The graph
is a symmetric ``scipy.sparse.csr_matrix``. Its connected components are those of the
6-connected fine free lattice (two face-adjacent fine free cells are in one cell or in
two cells sharing a patch).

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

from obstacles.clearance_field import box_distance
from obstacles.decomposition import CellDecomposition

FREE_SLACK_M = 1e-5  # > FCL_SLACK_M (1e-6): free cells are free for the FCL capsule too
MAX_ROOTS = 64  # root cubes of the subdivision (coarser roots: more levels)
MERGE_CAP = 8  # lattice units: the longest run of cubes joined into one graph cell
MAX_ROOT_PAIRS = 200_000  # (root, box) pairs per pass: roots are processed in chunks
_BITS = 21  # lattice index bits per axis in a packed code
_SQ3 = math.sqrt(3.0)
_OFFS = np.array([[(i >> 0) & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)],
                 dtype=np.int64)  # child offsets (x = bit 0, y = bit 1, z = bit 2)

__all__ = ["FREE_SLACK_M", "FreeSpace"]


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


def _subdivide(lo: np.ndarray, top: int, boxes: np.ndarray, bk: np.ndarray, u: float,
               r_free: float) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Top-down classification of the cubes ``lo`` (level ``top``) and their children.

    (cell, box) pairs are kept while ``dist(centre, box) <= R' + h``: a child's centre is
    within ``h - h_child`` of its parent's, so a box that matters to a child was in its
    parent's list (exact pruning). The clearance is the least box distance over the
    pairs (the merged boxes' union is the occupied set): no pair -> free; a pair within
    ``R' - h`` -> blocked; else split.
    """
    n_b = len(boxes)
    pc = np.repeat(np.arange(len(lo)), n_b)
    pb = np.tile(np.arange(n_b), len(lo))
    keys: list[np.ndarray] = []
    levels: list[np.ndarray] = []
    for level in range(top, -1, -1):
        edge = 1 << level
        h = 0.5 * _SQ3 * edge * u
        c = (lo + 0.5 * edge) * u
        d = box_distance(c[pc], boxes[pb, 0], boxes[pb, 1])
        near = d <= r_free + h
        pc, pb, d = pc[near], pb[near], d[near]
        has = np.bincount(pc, minlength=len(lo)) > 0
        blocked = np.bincount(pc[d + h <= r_free], minlength=len(lo)) > 0
        free = ~has
        keys.append(lo[free])
        levels.append(np.full(int(free.sum()), level, np.int64))
        if level == 0:
            break
        split = has & ~blocked
        half = edge >> 1
        idx = np.flatnonzero(split)
        kids = (lo[idx][:, None, :] + _OFFS[None] * half).reshape(-1, 3)
        valid = np.all((kids < bk[1]) & (kids + half > bk[0]), axis=1)
        slot = np.full(len(kids), -1, np.int64)
        slot[valid] = np.arange(int(valid.sum()))
        pos = np.full(len(lo), -1, np.int64)
        pos[idx] = np.arange(len(idx))
        keep = pos[pc] >= 0
        pp, pb = pos[pc[keep]], pb[keep]
        nc = slot[(pp[:, None] * 8 + np.arange(8)).reshape(-1)]
        nb = np.repeat(pb, 8)
        ok = nc >= 0
        pc, pb = nc[ok], nb[ok]
        lo = kids[valid]
    return keys, levels


def _merge_runs(lo: np.ndarray, hi: np.ndarray, cap: int
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Join touching boxes with the same cross-section into runs along x, then y, then
    z, each run cut into pieces of at most ``cap`` lattice units (from the run's start;
    a box of ``cap`` or more stays alone). Returns (lo, hi, box of each input box)."""
    member = np.arange(len(lo))
    for axis in range(3):
        if len(lo) < 2:
            break
        a, b = [k for k in range(3) if k != axis]
        order = np.lexsort((lo[:, axis], hi[:, b], lo[:, b], hi[:, a], lo[:, a]))
        sl, sh = lo[order], hi[order]
        join = np.zeros(len(sl), dtype=bool)
        join[1:] = ((sl[1:, a] == sl[:-1, a]) & (sh[1:, a] == sh[:-1, a])
                    & (sl[1:, b] == sl[:-1, b]) & (sh[1:, b] == sh[:-1, b])
                    & (sl[1:, axis] == sh[:-1, axis]))
        run = np.cumsum(~join) - 1
        run_lo = sl[~join][run, axis]
        piece = (sl[:, axis] - run_lo) // cap
        start = ~join
        start[1:] |= piece[1:] != piece[:-1]
        gid = np.cumsum(start) - 1
        first = np.flatnonzero(start)
        new_lo, new_hi = sl[first], sh[first].copy()
        new_hi[:, axis] = np.maximum.reduceat(sh[:, axis], first)
        box_of = np.empty(len(sl), np.int64)
        box_of[order] = gid
        member = box_of[member]
        lo, hi = new_lo, new_hi
    return lo, hi, member


class FreeSpace:
    """Free cells (boxes, clearance ``> radius_m`` everywhere) and their face graph.

    The octree's free leaves (``keys``, ``levels``: cubes, used for point location) are
    joined into the graph's *cells* (``lo_m``, ``hi_m``): runs of equal cubes along each
    axis, at most ``merge_cap`` lattice units long (default :data:`MERGE_CAP`; 1 keeps
    the cubes). The union is unchanged, so is every property above; the graph is the
    cubes' face graph with each cube replaced by its cell (a cell's edges are the union
    of its cubes'), several times fewer nodes where the octree is finest.
    """

    def __init__(self, keys: np.ndarray, levels: np.ndarray, u: float,
                 bounds_keys: np.ndarray, radius_m: float, build_s: float = 0.0,
                 merge_cap: int = 0) -> None:
        keys = np.asarray(keys, dtype=np.int64).reshape(-1, 3)  # cube lo, lattice units
        levels = np.asarray(levels, dtype=np.int64).reshape(-1)
        self._bk = np.asarray(bounds_keys, dtype=np.int64)
        # aligned to every cube size used (levels < _BITS - 1), and >= 0 one cell outside
        self._origin = ((self._bk[0] - 1) >> (_BITS - 1)) << (_BITS - 1)
        # cubes in (level, z, y, x) order: the face probes of one level are then sorted
        # queries for searchsorted (several times faster on big maps)
        order = np.lexsort((_pack(keys - self._origin), levels))
        self.keys, self.levels = keys[order], levels[order]
        self.min_cell_m = float(u)
        self.radius_m = float(radius_m)
        self.bounds_m = self._bk * self.min_cell_m
        size = (np.int64(1) << self.levels)[:, None]
        cube_lo = np.maximum(self.keys, self._bk[0])
        cube_hi = np.minimum(self.keys + size, self._bk[1])
        self._codes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for lv in np.unique(self.levels):
            idx = np.flatnonzero(self.levels == lv)
            codes = _pack((self.keys[idx] - self._origin) >> int(lv))
            order = np.argsort(codes)
            self._codes[int(lv)] = (codes[order], idx[order])
        t0 = time.perf_counter()
        src, dst = self._cube_pairs(cube_lo, cube_hi)
        self.merge_cap = int(merge_cap) if merge_cap > 0 else MERGE_CAP
        if self.merge_cap > 1:
            self.lo_keys, self.hi_keys, self.member = _merge_runs(cube_lo, cube_hi,
                                                                  self.merge_cap)
        else:
            self.lo_keys, self.hi_keys = cube_lo, cube_hi
            self.member = np.arange(len(cube_lo))
        self.lo_m = self.lo_keys * self.min_cell_m
        self.hi_m = self.hi_keys * self.min_cell_m
        self.centres_m = 0.5 * (self.lo_m + self.hi_m)
        self.build_s = build_s
        self.graph = self._graph(self.member[src], self.member[dst])
        self.graph_s = time.perf_counter() - t0

    @property
    def n_cells(self) -> int:
        return len(self.lo_keys)

    @property
    def n_edges(self) -> int:
        """Undirected edges."""
        return int(self.graph.nnz // 2)

    @classmethod
    def build(cls, decomp: CellDecomposition, radius_m: float,
              min_cell_m: float | None = None, merge_cap: int = 0) -> FreeSpace:
        """Subdivide the workspace of ``decomp`` (see the module docstring)."""
        t0 = time.perf_counter()
        if not (math.isfinite(radius_m) and radius_m >= 0):
            raise ValueError(f"radius must be finite and >= 0, got {radius_m!r}")
        u, bk = _lattice(decomp, min_cell_m)
        boxes = decomp.merged_occupied_boxes_m  # the same union, far fewer boxes
        ext = int(np.max(bk[1] - bk[0]))
        top = 0
        while (1 << top) < ext and math.prod(
                -(-int(e) // (1 << top)) for e in (bk[1] - bk[0])) > MAX_ROOTS:
            top += 1
        size = 1 << top
        g0 = np.floor_divide(bk[0], size)
        g1 = -np.floor_divide(-bk[1], size)
        axes = [np.arange(g0[i], g1[i]) * size for i in range(3)]
        roots = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        keys: list[np.ndarray] = []
        levels: list[np.ndarray] = []
        per = max(1, MAX_ROOT_PAIRS // max(len(boxes), 1))
        for s in range(0, len(roots), per):
            k, lv = _subdivide(roots[s:s + per], top, boxes, bk, u,
                               float(radius_m) + FREE_SLACK_M)
            keys += k
            levels += lv
        return cls(np.concatenate(keys), np.concatenate(levels), u, bk, radius_m,
                   build_s=time.perf_counter() - t0, merge_cap=merge_cap)

    # -- point location ------------------------------------------------------------
    def _locate_lattice(self, q: np.ndarray) -> np.ndarray:
        """Cube (octree leaf) index of points in lattice units (float), -1 outside."""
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
            cube = self._locate_lattice(p / self.min_cell_m)
        return np.where(cube >= 0, self.member[cube], -1)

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

    def _cube_pairs(self, lo_k: np.ndarray, hi_k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Face-adjacent cube pairs: each cube probes beyond its 6 face centres; a hit on
        a cube at least as big is a pair (equal sizes: once)."""
        lo, hi = lo_k.astype(float), hi_k.astype(float)
        mid = 0.5 * (lo + hi)
        cubes = np.arange(len(lo))
        src_l, dst_l = [], []
        for axis in range(3):
            for side in (0, 1):
                probe = mid.copy()
                probe[:, axis] = hi[:, axis] + 0.5 if side else lo[:, axis] - 0.5
                other = self._locate_lattice(probe)
                ok = other >= 0
                ok[ok] = (self.levels[other[ok]] > self.levels[ok]) | (
                    (self.levels[other[ok]] == self.levels[ok]) & (other[ok] > cubes[ok]))
                src_l.append(cubes[ok])
                dst_l.append(other[ok])
        return np.concatenate(src_l), np.concatenate(dst_l)

    def _graph(self, a: np.ndarray, b: np.ndarray) -> sparse.csr_matrix:
        """Symmetric csr of the cell pairs (self pairs dropped, duplicates merged),
        weight = centre -> patch centre -> centre."""
        n = self.n_cells
        keep = a != b
        a, b = np.minimum(a[keep], b[keep]), np.maximum(a[keep], b[keep])
        code = np.unique(a * np.int64(n) + b)
        a, b = code // n, code % n
        f = 0.5 * (np.maximum(self.lo_m[a], self.lo_m[b]) + np.minimum(self.hi_m[a],
                                                                       self.hi_m[b]))
        w = (np.linalg.norm(self.centres_m[a] - f, axis=1)
             + np.linalg.norm(f - self.centres_m[b], axis=1))
        m = sparse.coo_matrix((np.concatenate([w, w]), (np.concatenate([a, b]),
                                                        np.concatenate([b, a]))),
                              shape=(n, n))
        return m.tocsr()
