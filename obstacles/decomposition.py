"""Cell decomposition of the workspace: an adaptive octree on OctoMap's grid (§4.2, eq 27).

The paper's obstacle step (§4.2, eq 27; docs/spec/guidance-math.md §13) asks whether a proposed
position lies in an *occupied cell* and where the nearest *empty cell* is. This module
cuts the workspace into non-overlapping axis-aligned cells whose union is exactly the
workspace: cells of edge ``resolution_m`` at obstacle boundaries, merged into big cells
where the space is homogeneous (fully free or fully occupied).

Grid and workspace. Cells live on OctoMap's key grid: key ``k`` (0..65535 per axis)
covers ``[(k - 32768) r, (k - 32767) r)`` with ``r = resolution_m``, and a node of level
``L`` (0 = finest, 16 = OctoMap's root) covers ``2**L`` keys starting at a multiple of
``2**L``. The workspace ``bounds_m`` (default: the box around all obstacles and file
voxels + 50 m, as docs/spec/mission-format.md says) is snapped *outward* to multiples of ``r``, so
every fine cell is a whole OctoMap voxel; :attr:`CellDecomposition.bounds_m` is the
snapped box and "exactly the workspace" refers to it. It must fit OctoMap's key range
(``|x| < 32768 r``).

Occupancy rule (conservative). A fine cell is occupied when its closed box meets a
closed obstacle (:mod:`obstacles.primitives` exact tests, widened by ``TOL_M``), or when
it overlaps a positive volume of an occupied leaf voxel of the ``.bt`` file
(``map.file``; see :func:`obstacles.octomap_file.read_bt_occupied`). Closed sets mean
that a cell touching an obstacle only on a face, edge or corner is occupied too: a box
whose faces lie on cell faces also claims the one-cell layer around it. File voxels
use the open overlap instead, so a file voxel becomes exactly the cells it overlaps:
the same voxels when the file's resolution ``R`` equals ``resolution_m``, its
``(R / r)**3`` sub-cells when ``R`` is an integer multiple of ``r``, and the covering
cells (a superset) when the file is finer or not aligned. Only the file's voxels
inside the workspace are used (with explicit bounds).

Why our own subdivision and not ``octomap.OcTree.updateNode``: OctoMap only sets
voxels one by one at the finest depth (a 100 m building at 0.1 m would be 1e9 calls),
its cells are aligned to its global grid so they cannot tile an arbitrary box, and it
has no "cell meets a sphere" test. So the octree is built here level by level with
numpy masks over (cell, obstacle) pairs -- a cell with no pair is a free leaf, a cell
inside one obstacle is an occupied leaf, the others split into 8 -- and then occupied
siblings are merged bottom-up (a cell may be covered by several obstacles together).
The cells are OctoMap nodes by construction, so the result is exported *exactly* as an
OctoMap ``.bt`` file (:mod:`obstacles.octomap_file`), which is what python-fcl's
``OcTree`` reads. Occupied cells are always whole OctoMap nodes inside the workspace;
free cells may be nodes clipped by the workspace boundary. Cost: about 2.5 s for 1e6
occupied cells (4.9e6 occupied fine cells) on the benchmark machine.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from obstacles.octomap_read import read_bt_occupied
from obstacles.primitives import (
    Primitive,
    pack,
    pairs_contain_box,
    pairs_intersect,
    primitives_from_specs,
)

KEY_ORIGIN = 32768  # OctoMap's tree_max_val: key of the voxel starting at 0
TREE_DEPTH = 16  # OctoMap's fixed depth
MAX_LEAF_LEVEL = TREE_DEPTH - 1  # the root is always an inner node in a .bt file
DEFAULT_PADDING_M = 50.0  # docs/spec/mission-format.md: default bounds = objects + 50 m
TOL_M = 1e-9  # widening of the closed cell / obstacle test (only makes cells occupied)
_OFFSETS = np.array([[(i >> 0) & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)],
                    dtype=np.int64)  # OctoMap child index: x = bit 0, y = bit 1, z = bit 2


def pack_keys(keys: np.ndarray) -> np.ndarray:
    """(n, 3) keys (< 2**16) as one int64 each: ``x | y << 16 | z << 32``."""
    k = np.asarray(keys, dtype=np.int64)
    return k[:, 0] | (k[:, 1] << 16) | (k[:, 2] << 32)


def unpack_keys(codes: np.ndarray) -> np.ndarray:
    """Inverse of :func:`pack_keys`."""
    c = np.asarray(codes, dtype=np.int64)
    return np.stack([c & 0xFFFF, (c >> 16) & 0xFFFF, (c >> 32) & 0xFFFF], axis=1)


def keys_to_m(keys: np.ndarray, resolution_m: float) -> np.ndarray:
    """Coordinate of key boundaries (the low corner of a key), m."""
    return (np.asarray(keys, dtype=np.int64) - KEY_ORIGIN) * resolution_m


@dataclass(frozen=True, eq=False)
class CellDecomposition:
    """The workspace cut into occupied and free cells (all boxes ENU, metres).

    Occupied cells are OctoMap nodes ``(occupied_level, occupied_key_lo)``: the node
    covers keys ``[lo, lo + 2**level)`` per axis. Free cells are key boxes
    ``[free_key_lo, free_key_hi)`` (nodes, possibly clipped by the workspace).
    """

    resolution_m: float
    workspace_key_lo: np.ndarray  # (3,) int64, inclusive
    workspace_key_hi: np.ndarray  # (3,) int64, exclusive
    occupied_key_lo: np.ndarray  # (N, 3) int64
    occupied_level: np.ndarray  # (N,) int64
    free_key_lo: np.ndarray  # (M, 3) int64
    free_key_hi: np.ndarray  # (M, 3) int64
    build_s: float = 0.0
    _cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def bounds_m(self) -> np.ndarray:
        """The (snapped) workspace ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]``."""
        return np.stack([keys_to_m(self.workspace_key_lo, self.resolution_m),
                         keys_to_m(self.workspace_key_hi, self.resolution_m)])

    @property
    def n_occupied(self) -> int:
        return len(self.occupied_level)

    @property
    def n_free(self) -> int:
        return len(self.free_key_lo)

    @property
    def occupied_key_hi(self) -> np.ndarray:
        return self.occupied_key_lo + (np.int64(1) << self.occupied_level)[:, None]

    @property
    def occupied_boxes_m(self) -> np.ndarray:
        """(N, 2, 3) ``[lo, hi]`` of the occupied cells."""
        if "occ" not in self._cache:
            r = self.resolution_m
            self._cache["occ"] = np.stack(
                [keys_to_m(self.occupied_key_lo, r), keys_to_m(self.occupied_key_hi, r)], 1)
        return self._cache["occ"]

    @property
    def free_boxes_m(self) -> np.ndarray:
        """(M, 2, 3) ``[lo, hi]`` of the free cells."""
        if "free" not in self._cache:
            r = self.resolution_m
            self._cache["free"] = np.stack(
                [keys_to_m(self.free_key_lo, r), keys_to_m(self.free_key_hi, r)], 1)
        return self._cache["free"]

    @property
    def merged_occupied_boxes_m(self) -> np.ndarray:
        """(K, 2, 3) the occupied set as fewer, bigger disjoint boxes with the same union.

        Occupied cells with the same cross-section that touch are joined into runs
        along x, then y, then z (twice): walls of fine cells become single boxes,
        typically 25-30x fewer boxes than cells. Not OctoMap nodes; used where only
        the union matters (FCL box manager, distance).
        """
        if "merged" not in self._cache:
            lo, hi = merge_key_boxes(self.occupied_key_lo, self.occupied_key_hi)
            r = self.resolution_m
            self._cache["merged"] = np.stack([keys_to_m(lo, r), keys_to_m(hi, r)], 1)
        return self._cache["merged"]

    @property
    def n_occupied_fine(self) -> int:
        """Occupied volume in fine cells (``resolution_m`` cubes)."""
        return int(np.sum(np.int64(1) << (3 * self.occupied_level)))

    def occupied_at(self, p_m: Any) -> np.ndarray:
        """Whether the fine cell holding each point is occupied ((n, 3) -> (n,) bool).

        A point on a cell face belongs to the cell above it (``floor``); points outside
        the workspace are free. Point location by per-level sorted node codes.
        """
        p = np.atleast_2d(np.asarray(p_m, dtype=float))
        keys = np.floor(p / self.resolution_m).astype(np.int64) + KEY_ORIGIN
        inside = np.all((keys >= self.workspace_key_lo) & (keys < self.workspace_key_hi), 1)
        out = np.zeros(len(p), dtype=bool)
        for level, codes in self._level_codes().items():
            c = pack_keys(np.where(inside[:, None], keys, 0) >> level)
            j = np.searchsorted(codes, c)
            hit = (j < len(codes)) & (codes[np.minimum(j, len(codes) - 1)] == c)
            out |= hit & inside
        return out

    def _level_codes(self) -> dict[int, np.ndarray]:
        if "codes" not in self._cache:
            d = {}
            for level in np.unique(self.occupied_level):
                sel = self.occupied_level == level
                d[int(level)] = np.sort(pack_keys(self.occupied_key_lo[sel] >> level))
            self._cache["codes"] = d
        return self._cache["codes"]


def _merge_along(lo: np.ndarray, hi: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Join disjoint key boxes with equal extent on the other axes that touch on ``axis``."""
    a, b = [k for k in range(3) if k != axis]
    order = np.lexsort((lo[:, axis], hi[:, b], lo[:, b], hi[:, a], lo[:, a]))
    lo, hi = lo[order], hi[order]
    join = np.zeros(len(lo), dtype=bool)
    join[1:] = ((lo[1:, a] == lo[:-1, a]) & (hi[1:, a] == hi[:-1, a])
                & (lo[1:, b] == lo[:-1, b]) & (hi[1:, b] == hi[:-1, b])
                & (lo[1:, axis] == hi[:-1, axis]))
    start = ~join
    group = np.cumsum(start) - 1
    new_lo, new_hi = lo[start], hi[start].copy()
    top = np.zeros(len(new_lo), dtype=np.int64)
    np.maximum.at(top, group, hi[:, axis])
    new_hi[:, axis] = top
    return new_lo, new_hi


def merge_key_boxes(lo: np.ndarray, hi: np.ndarray, passes: int = 2
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Fewer disjoint key boxes ``[lo, hi)`` with the same union (runs along x, y, z)."""
    lo, hi = np.asarray(lo, np.int64), np.asarray(hi, np.int64)
    if len(lo) < 2:
        return lo.copy(), hi.copy()
    for _ in range(passes):
        n = len(lo)
        for axis in range(3):
            lo, hi = _merge_along(lo, hi, axis)
        if len(lo) == n:
            break
    return lo, hi


def snap_bounds_keys(bounds_m: Any, resolution_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Workspace bounds snapped outward to the key grid: ``(key_lo, key_hi)``, hi exclusive."""
    b = np.asarray(bounds_m, dtype=float).reshape(2, 3)
    if not np.all(np.isfinite(b)) or np.any(b[1] <= b[0]):
        raise ValueError(f"map bounds must be finite with min < max, got {b.tolist()}")
    lo = np.floor(b[0] / resolution_m + 1e-9).astype(np.int64) + KEY_ORIGIN
    hi = np.ceil(b[1] / resolution_m - 1e-9).astype(np.int64) + KEY_ORIGIN
    hi = np.maximum(hi, lo + 1)
    if np.any(lo < 0) or np.any(hi > 1 << TREE_DEPTH):
        lim = KEY_ORIGIN * resolution_m
        raise ValueError(f"map bounds {b.tolist()} exceed OctoMap's range +-{lim:g} m at "
                         f"resolution {resolution_m:g} m")
    return lo, hi


def default_bounds_m(shapes: list[Primitive], extra_boxes_m: np.ndarray | None = None,
                     padding_m: float = DEFAULT_PADDING_M) -> np.ndarray:
    """Box around all obstacles (and file voxels) + ``padding_m`` (docs/spec/mission-format.md)."""
    boxes = [s.aabb_m for s in shapes]
    if extra_boxes_m is not None and len(extra_boxes_m):
        boxes.append(np.stack([extra_boxes_m[:, 0].min(0), extra_boxes_m[:, 1].max(0)]))
    if not boxes:
        raise ValueError("map bounds are needed when there are no obstacles and no map file")
    lo = np.min([b[0] for b in boxes], axis=0) - padding_m
    hi = np.max([b[1] for b in boxes], axis=0) + padding_m
    return np.stack([lo, hi])


def decompose(obstacles: Iterable[Any] = (), resolution_m: float = 1.0,
              bounds_m: Any = None, bt_file: str | Path | None = None,
              voxel_boxes_m: np.ndarray | None = None) -> CellDecomposition:
    """Build the adaptive octree of the workspace.

    ``obstacles``: shapes of :mod:`obstacles.primitives` or mission specs (duck typed);
    ``bt_file``: an OctoMap ``.bt`` whose occupied leaves are merged in;
    ``voxel_boxes_m``: further (K, 2, 3) occupied boxes with the same positive-volume
    rule as file voxels (used by tests and to merge maps already in memory).
    """
    import time

    t0 = time.perf_counter()
    r = float(resolution_m)
    if not (math.isfinite(r) and r > 0):
        raise ValueError(f"map resolution must be > 0, got {resolution_m!r}")
    shapes = primitives_from_specs(obstacles)
    vox = np.zeros((0, 2, 3)) if voxel_boxes_m is None else np.asarray(voxel_boxes_m, float)
    vox = vox.reshape(-1, 2, 3)
    if bt_file is not None:
        vox = np.concatenate([vox, read_bt_occupied(bt_file).boxes_m])
    if bounds_m is None:
        bounds_m = default_bounds_m(shapes, vox)
    ws_lo, ws_hi = snap_bounds_keys(bounds_m, r)

    prm = pack(shapes)
    # file voxels as key boxes: every key box the voxel overlaps with positive volume
    ibox = np.concatenate([np.floor(vox[:, 0] / r + 1e-9), np.ceil(vox[:, 1] / r - 1e-9)],
                          axis=1).astype(np.int64) + KEY_ORIGIN
    ibox = ibox[np.all(ibox[:, 3:] > ibox[:, :3], axis=1)]
    ibox = ibox[np.all((ibox[:, :3] < ws_hi) & (ibox[:, 3:] > ws_lo), axis=1)]
    prm["ibox"] = ibox

    occ_lo, occ_lv, free_lo, free_hi = _top_down(prm, ws_lo, ws_hi, r)
    occ_lo, occ_lv = _merge_occupied(occ_lo, occ_lv)
    return CellDecomposition(r, ws_lo, ws_hi, occ_lo, occ_lv, free_lo, free_hi,
                             build_s=time.perf_counter() - t0)


def _top_down(prm: dict[str, np.ndarray], ws_lo: np.ndarray, ws_hi: np.ndarray,
              r: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Level-by-level subdivision from OctoMap's root over (cell, obstacle) pairs."""
    lo = np.zeros((1, 3), dtype=np.int64)
    pairs = {k: (np.zeros(len(v), np.int64), np.arange(len(v))) for k, v in prm.items()}
    forced = np.zeros((0, 3), dtype=np.int64)  # fully occupied cells crossing the boundary
    occ_lo: list[np.ndarray] = []
    occ_lv: list[np.ndarray] = []
    free_lo: list[np.ndarray] = []
    free_hi: list[np.ndarray] = []
    for level in range(TREE_DEPTH, -1, -1):
        size = np.int64(1) << level
        clo, chi = np.maximum(lo, ws_lo), np.minimum(lo + size, ws_hi)
        inside = np.all((lo >= ws_lo) & (lo + size <= ws_hi), axis=1)
        flo, fhi = (clo - KEY_ORIGIN) * r, (chi - KEY_ORIGIN) * r
        n = len(lo)
        has = np.zeros(n, dtype=bool)
        full = np.zeros(n, dtype=bool)
        for kind, (b, s) in pairs.items():
            if not len(b):
                continue
            p = prm[kind][s]
            if kind == "ibox":
                keep = np.all((p[:, :3] < chi[b]) & (clo[b] < p[:, 3:]), axis=1)
            else:
                keep = pairs_intersect(kind, p, flo[b], fhi[b], TOL_M)
            b, s, p = b[keep], s[keep], p[keep]
            has[b] = True
            if kind == "ibox":
                cont = np.all((p[:, :3] <= clo[b]) & (chi[b] <= p[:, 3:]), axis=1)
            else:
                cont = pairs_contain_box(kind, p, flo[b], fhi[b])
            full[b[cont]] = True
            pairs[kind] = (b, s)
        free = ~has
        free_lo.append(clo[free])
        free_hi.append(chi[free])
        leaf = has & inside & (full | (level == 0))
        if level > MAX_LEAF_LEVEL:
            leaf[:] = False
        occ_lo.append(lo[leaf])
        occ_lv.append(np.full(int(leaf.sum()), level, np.int64))
        # forced cells from the level above: all occupied; inside ones are leaves
        f_in = np.all((forced >= ws_lo) & (forced + size <= ws_hi), axis=1)
        if level <= MAX_LEAF_LEVEL:
            occ_lo.append(forced[f_in])
            occ_lv.append(np.full(int(f_in.sum()), level, np.int64))
        else:
            f_in[:] = False
        if level == 0:
            break
        half = size >> 1
        split = has & ~leaf & ~full
        new_forced = np.concatenate([lo[has & full & ~leaf], forced[~f_in]])
        forced = _children(new_forced, half, ws_lo, ws_hi)[0]
        idx = np.flatnonzero(split)
        kids, valid = _children(lo[idx], half, ws_lo, ws_hi)
        # new index of each (split cell, child) slot, -1 when the child is outside
        slot = np.full(len(idx) * 8, -1, np.int64)
        slot[valid] = np.arange(int(valid.sum()))
        pos = np.full(n, -1, np.int64)
        pos[idx] = np.arange(len(idx))
        for kind, (b, s) in pairs.items():
            pb = pos[b]
            ok = pb >= 0
            b, s, pb = b[ok], s[ok], pb[ok]
            nb = slot[(pb[:, None] * 8 + np.arange(8)).reshape(-1)]
            ns = np.repeat(s, 8)
            keep = nb >= 0
            pairs[kind] = (nb[keep], ns[keep])
        lo = kids
    return (np.concatenate(occ_lo), np.concatenate(occ_lv),
            np.concatenate(free_lo), np.concatenate(free_hi))


def _children(lo: np.ndarray, half: np.int64, ws_lo: np.ndarray,
              ws_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The children (lo keys) of each cell that overlap the workspace, and the mask of
    those among all ``8 len(lo)`` child slots."""
    kids = (lo[:, None, :] + _OFFSETS[None] * half).reshape(-1, 3)
    valid = np.all((kids < ws_hi) & (kids + half > ws_lo), axis=1)
    return kids[valid], valid


def _merge_occupied(lo: np.ndarray, lv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge 8 occupied siblings into their parent, finest level first."""
    out_lo: list[np.ndarray] = []
    out_lv: list[np.ndarray] = []
    carry = np.zeros((0, 3), np.int64)
    for level in range(0, MAX_LEAF_LEVEL + 1):
        cur = np.concatenate([lo[lv == level], carry])
        if level == MAX_LEAF_LEVEL or not len(cur):
            out_lo.append(cur)
            out_lv.append(np.full(len(cur), level, np.int64))
            carry = np.zeros((0, 3), np.int64)
            continue
        parent = cur & ~((np.int64(1) << (level + 1)) - 1)
        _, inv, counts = np.unique(pack_keys(parent), return_inverse=True, return_counts=True)
        merged = counts[inv] == 8
        out_lo.append(cur[~merged])
        out_lv.append(np.full(int((~merged).sum()), level, np.int64))
        carry = unpack_keys(np.unique(pack_keys(parent[merged])))
    return np.concatenate(out_lo), np.concatenate(out_lv)
