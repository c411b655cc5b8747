"""The part of :class:`obstacles.occupancy.OccupancyMap` every backend answers the same
way: straight from its :class:`~obstacles.decomposition.CellDecomposition`."""

from __future__ import annotations

import numpy as np

from obstacles.decomposition import CellDecomposition


class CellMap:
    """Holds the decomposition and its occupied boxes; the backends add the queries."""

    def __init__(self, decomp: CellDecomposition) -> None:
        self.decomposition = decomp
        self._occ = decomp.occupied_boxes_m

    @property
    def resolution_m(self) -> float:
        return self.decomposition.resolution_m

    @property
    def bounds_m(self) -> np.ndarray:
        return self.decomposition.bounds_m

    @property
    def occupied_boxes(self) -> np.ndarray:
        return self._occ

    @property
    def n_occupied(self) -> int:
        return len(self._occ)
