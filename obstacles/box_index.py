"""The nearest free cell: the "move to the nearest empty cell" of §4.2 (eq 27).

:class:`FreeCellIndex` returns the centre of the nearest free *fine* cell (edge
``resolution_m``). A merged free cell counts as the fine cells it is made of, so a
vehicle next to a big free cell is sent one fine cell away, not to the big cell's
distant centre. Inside a box the fine-cell centres form a product lattice and the
nearest one is found per axis (:func:`obstacles.brute_force.lattice_distance_sq`). FCL
has no free-space query at all (its ``OcTree`` ignores free and unknown nodes), so the
FCL maps share this index.

How. Boxes are grouped by half-diagonal (classes a factor 2 apart); each class with
at least ``MIN_TREE`` boxes gets a ``scipy.spatial.cKDTree`` of centres, the rest are
scanned with numpy. A box whose nearest lattice point is at distance ``< best`` has its
centre within ``best + h`` of the point (lattice distance >= distance to the box >=
distance to its centre - h). So: a first guess from a ball query grown from a hint,
then one ball query of radius ``best + h`` per class finds every box that can beat
it. The answer is exact. (``cKDTree.query`` costs ~50 us per call on this machine,
``query_ball_point`` ~18 us, so only ball queries are used.)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from obstacles.brute_force import lattice_distance_sq

MIN_TREE = 256  # classes with fewer boxes are scanned with numpy


class _BoxIndex:
    """Exact nearest box under a metric that is >= the point-box distance (a base for
    other metrics, e.g. distance to occupied cells, if ever needed)."""

    def __init__(self, boxes_m: np.ndarray) -> None:
        boxes = np.asarray(boxes_m, dtype=float).reshape(-1, 2, 3)
        self.n = len(boxes)
        half = 0.5 * np.linalg.norm(boxes[:, 1] - boxes[:, 0], axis=1)
        h0 = float(half.min()) if self.n else 1.0
        cls = np.floor(np.log2(np.maximum(half / h0, 1.0)) + 1e-9).astype(int)
        self._trees: list[tuple[cKDTree, np.ndarray, float]] = []
        scan = []
        for c in np.unique(cls):
            sel = cls == c
            if sel.sum() >= MIN_TREE:
                g = boxes[sel]
                self._trees.append((cKDTree(0.5 * (g[:, 0] + g[:, 1])), g,
                                    float(half[sel].max())))
            else:
                scan.append(boxes[sel])
        self._scan = np.concatenate(scan) if scan else np.zeros((0, 2, 3))

    def __len__(self) -> int:
        return self.n

    def _metric(self, p: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        raise NotImplementedError

    def _nearest(self, p: np.ndarray, hint_m: float = 0.0) -> tuple[float, np.ndarray | None]:
        """(squared metric distance, witness point) of the nearest box.

        ``hint_m``: a guess of the answer (a lower bound is fine) to size the first
        ball query; the answer does not depend on it.
        """
        best, best_c = math.inf, None

        def offer(boxes: np.ndarray) -> None:
            nonlocal best, best_c
            d2, c = self._metric(p, boxes)
            j = int(d2.argmin())
            if d2[j] < best:
                best = float(d2[j])
                best_c = None if c is None else c[j]

        if len(self._scan):
            offer(self._scan)
        for tree, boxes, h in self._trees:
            if best == 0.0:
                break
            # grow a ball until it holds a centre (or reaches the current best) ...
            radius = max(hint_m, 0.0) + 2.0 * h
            searched = 0.0
            while math.isinf(best) or radius < math.sqrt(best) + h:
                idx = tree.query_ball_point(p, radius)
                searched = radius
                if idx:
                    offer(boxes[idx])
                    break
                radius = 1.5 * radius + 2.0 * h
            # ... then every centre that can beat the best
            r_all = math.sqrt(best) + h + 1e-9
            if r_all > searched:
                idx = tree.query_ball_point(p, r_all)
                if idx:
                    offer(boxes[idx])
        return best, best_c


class FreeCellIndex(_BoxIndex):
    """Exact nearest free fine-cell centre over (M, 2, 3) free boxes."""

    def __init__(self, free_boxes_m: np.ndarray, resolution_m: float) -> None:
        self.resolution_m = float(resolution_m)
        super().__init__(free_boxes_m)

    def _metric(self, p: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return lattice_distance_sq(p, boxes, self.resolution_m)

    def nearest(self, p_m: Any) -> np.ndarray | None:
        """Centre of the nearest free fine cell, ``None`` when there is no free cell."""
        if not self.n:
            return None
        _, c = self._nearest(np.asarray(p_m, dtype=float).reshape(3), self.resolution_m)
        return None if c is None else np.array(c, dtype=float)
