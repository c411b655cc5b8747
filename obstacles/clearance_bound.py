"""A cheap, never-optimistic lower bound on clearance: the fast path of the step check.

Most guidance steps (§4.2, eq 27; docs/spec/guidance-math.md §13) are nowhere near an obstacle, and
calling FCL from Python costs several microseconds before it does any work. This grid
answers "certainly free" for those steps in about a microsecond, and "don't know" for
the rest, which then go to the exact check. It can only be wrong on the safe side.

Construction. A coarse grid of edge ``cell_m`` over the workspace (at most
``max_cells`` cells, no finer than ``min_cell_m``, the map resolution); a coarse cell
is *marked* when it meets any occupied box (closed, so touching counts).
``scipy.ndimage.distance_transform_edt`` gives, for each coarse cell ``A``, the
distance ``e(A)`` between its centre and the nearest marked cell's centre. For any
point ``x`` in ``A`` and any occupied point ``y`` (in some marked ``B``),
``|x - y| >= |c_A - c_B| - |x - c_A| - |y - c_B| >= (e(A) - sqrt 3) cell_m``: that is
the bound (0 for marked cells), stored as float32 rounded down.

Use. The capsule of a step lies in the ball of radius ``L / 2 + r`` around the step's
midpoint; if the bound at the midpoint's cell is larger, no occupied point is within
reach and the step is free. Outside the grid (or if the capsule's bounding box misses
the occupied set's bounding box) the bounding-box test alone is used.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

MAX_CELLS = 2_000_000


class ClearanceBound:
    """Lower bound of the distance to the occupied set, on a coarse grid."""

    def __init__(self, occupied_boxes_m: np.ndarray, bounds_m: np.ndarray,
                 cell_m: float | None = None, max_cells: int = MAX_CELLS,
                 min_cell_m: float = 0.0) -> None:
        occ = np.asarray(occupied_boxes_m, dtype=float).reshape(-1, 2, 3)
        b = np.asarray(bounds_m, dtype=float).reshape(2, 3)
        ext = b[1] - b[0]
        if cell_m is None:
            cell_m = float(np.cbrt(np.prod(ext) / max_cells))
        cell_m = max(float(cell_m), float(np.max(ext)) / 4096.0, min_cell_m, 1e-6)
        shape = np.maximum(np.ceil(ext / cell_m).astype(np.int64), 1)
        while int(np.prod(shape)) > max_cells:
            cell_m *= 1.1
            shape = np.maximum(np.ceil(ext / cell_m).astype(np.int64), 1)
        self.cell_m = cell_m
        self.origin_m = b[0].copy()
        self.shape = tuple(int(s) for s in shape)
        self.n_occupied = len(occ)
        if len(occ):
            self.occ_lo = occ[:, 0].min(0)
            self.occ_hi = occ[:, 1].max(0)
        else:
            self.occ_lo = np.full(3, math.inf)
            self.occ_hi = np.full(3, -math.inf)
        self._olo = self.occ_lo.tolist()
        self._ohi = self.occ_hi.tolist()
        self._o = self.origin_m.tolist()
        self._inv = 1.0 / cell_m  # (FclMap.sweep_hits inlines the grid test: keep in step)
        self._n = list(self.shape)
        if len(occ):
            marked = self._mark(occ)
            e = ndimage.distance_transform_edt(~marked)
            lb = np.maximum((e - math.sqrt(3.0)) * cell_m, 0.0)
            lb = np.nextafter(lb.astype(np.float32), np.float32(0)) * (1 - 1e-6)
            lb[marked] = 0.0
            self.bound = np.ascontiguousarray(np.maximum(lb, 0.0), dtype=np.float32)
        else:
            self.bound = np.full(self.shape, np.inf, np.float32)
        self._flat = self.bound.reshape(-1).data  # a memoryview: fastest scalar reads

    def _mark(self, occ: np.ndarray) -> np.ndarray:
        """Coarse cells meeting any box: corner increments + 3-D prefix sum."""
        n = np.array(self.shape)
        i_lo = np.clip(np.floor((occ[:, 0] - self.origin_m) / self.cell_m - 1e-9), 0, n - 1)
        i_hi = np.clip(np.floor((occ[:, 1] - self.origin_m) / self.cell_m + 1e-9), 0, n - 1)
        i_lo, i_hi = i_lo.astype(np.int64), i_hi.astype(np.int64) + 1
        acc = np.zeros(tuple(n + 1), np.int64)
        for sx in (0, 1):
            for sy in (0, 1):
                for sz in (0, 1):
                    ix = i_hi[:, 0] if sx else i_lo[:, 0]
                    iy = i_hi[:, 1] if sy else i_lo[:, 1]
                    iz = i_hi[:, 2] if sz else i_lo[:, 2]
                    sign = -1 if (sx + sy + sz) % 2 else 1
                    np.add.at(acc, (ix, iy, iz), sign)
        acc = acc.cumsum(0).cumsum(1).cumsum(2)
        return acc[:-1, :-1, :-1] > 0

    def capsule_is_clear(self, x0: float, y0: float, z0: float, x1: float, y1: float,
                         z1: float, r: float) -> bool:
        """True only if the capsule certainly misses every occupied box (floats in)."""
        mx, my, mz = 0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (z0 + z1)
        o, inv, n = self._o, self._inv, self._n
        fi, fj, fk = (mx - o[0]) * inv, (my - o[1]) * inv, (mz - o[2]) * inv
        if 0.0 <= fi < n[0] and 0.0 <= fj < n[1] and 0.0 <= fk < n[2]:
            dx, dy, dz = x1 - x0, y1 - y0, z1 - z0
            reach = 0.5 * math.sqrt(dx * dx + dy * dy + dz * dz) + r
            return self._flat[(int(fi) * n[1] + int(fj)) * n[2] + int(fk)] > reach
        # outside the grid: only the occupied set's bounding box is known
        olo, ohi = self._olo, self._ohi
        return (min(x0, x1) - r > ohi[0] or max(x0, x1) + r < olo[0]
                or min(y0, y1) - r > ohi[1] or max(y0, y1) + r < olo[1]
                or min(z0, z1) - r > ohi[2] or max(z0, z1) + r < olo[2])

    def lower_bound_m(self, x: float, y: float, z: float) -> float:
        """Lower bound of the clearance of a point: the larger of the grid's bound and
        the distance to the occupied set's bounding box."""
        olo, ohi = self._olo, self._ohi
        gx = max(olo[0] - x, 0.0, x - ohi[0])
        gy = max(olo[1] - y, 0.0, y - ohi[1])
        gz = max(olo[2] - z, 0.0, z - ohi[2])
        box_d = math.sqrt(gx * gx + gy * gy + gz * gz)
        o, inv, n = self._o, self._inv, self._n
        i = math.floor((x - o[0]) * inv)
        j = math.floor((y - o[1]) * inv)
        k = math.floor((z - o[2]) * inv)
        if 0 <= i < n[0] and 0 <= j < n[1] and 0 <= k < n[2]:
            return max(self._flat[(i * n[1] + j) * n[2] + k], box_d)
        return box_d
