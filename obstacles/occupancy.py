"""What the obstacle step needs from a map (§4.2, eq 27), and the factory that builds one.

:class:`OccupancyMap` is the protocol the companion's obstacle step (docs/spec/guidance-math.md §13)
programs against: is a proposed step's swept volume free (:meth:`sweep_hits`), how far
is the nearest occupied cell (:meth:`clearance_m`, for ``map.detection_range``), and
where is the nearest empty cell (:meth:`nearest_free_cell`). All points are ENU metres.
The radius of a check is the vehicle's body radius plus ``map.safety_margin``; the
caller adds them. Outside the workspace nothing is occupied (a geofence is separate).

Backends (same answers, checked against each other in the tests):

- ``fcl_octree``: :class:`obstacles.fcl_map.FclOcTreeMap`, python-fcl ``OcTree`` (step
  checks; clearance from a box manager of merged boxes);
- ``fcl_boxes``: :class:`obstacles.fcl_map.FclBoxMap`, python-fcl boxes (merged runs of
  cells) in a dynamic AABB tree; ``FclBoxMap(decomp, merge_cells=False)`` has one box
  per cell;
- ``brute_force``: :class:`obstacles.brute_force.BruteForceMap`, numpy over every cell
  (the reference; O(N) per query).

``backend="auto"`` picks :data:`AUTO_BACKEND`, the fastest correct one in
``benchmarks/results/obstacles.md``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from obstacles.brute_force import BruteForceMap
from obstacles.decomposition import CellDecomposition, decompose
from obstacles.fcl_map import FclBoxMap, FclOcTreeMap

# chosen by benchmarks/bench_obstacles.py (results/obstacles.md): at 1e5 cells the octree is
# ~1.5 us slower than merged boxes on 2 m steps near obstacles but ~2.4x faster on long
# steps (the guard also checks stopping distances up to the detection range)
AUTO_BACKEND = "fcl_octree"
BACKENDS = ("fcl_octree", "fcl_boxes", "brute_force")


@runtime_checkable
class OccupancyMap(Protocol):
    """Occupied cells of the workspace and the queries of the obstacle step."""

    name: str

    @property
    def resolution_m(self) -> float:
        """Finest cell edge, m."""
        ...

    @property
    def bounds_m(self) -> np.ndarray:
        """(2, 3) workspace ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` (snapped), m."""
        ...

    @property
    def occupied_boxes(self) -> np.ndarray:
        """(N, 2, 3) ``[lo, hi]`` of the occupied cells, m."""
        ...

    @property
    def n_occupied(self) -> int:
        """Number of occupied cells (merged cells count once)."""
        ...

    def sweep_hits(self, p0_m: Any, p1_m: Any, radius_m: float) -> bool:
        """Does a sphere of ``radius_m`` moved from ``p0_m`` to ``p1_m`` (the capsule)
        touch an occupied cell? Exact or conservative: never a false "free"."""
        ...

    def clearance_m(self, p_m: Any, max_range_m: float = math.inf) -> float:
        """Distance to the nearest occupied cell (0 inside one); ``inf`` if farther than
        ``max_range_m``."""
        ...

    def nearest_free_cell(self, p_m: Any) -> np.ndarray | None:
        """Centre of the nearest free cell of edge ``resolution_m``; ``None`` if none."""
        ...


def map_from_decomposition(decomp: CellDecomposition, backend: str = "auto",
                           fast_path: bool = True) -> OccupancyMap:
    """Wrap a decomposition in the chosen backend."""
    name = AUTO_BACKEND if backend == "auto" else backend
    if name == "fcl_octree":
        return FclOcTreeMap(decomp, fast_path=fast_path)
    if name == "fcl_boxes":
        return FclBoxMap(decomp, fast_path=fast_path)
    if name == "brute_force":
        return BruteForceMap(decomp)
    raise ValueError(f"unknown map backend {backend!r} (auto, {', '.join(BACKENDS)})")


def build_map(obstacles: Iterable[Any], resolution_m: float = 1.0, bounds_m: Any = None,
              bt_file: str | Path | None = None, backend: str = "auto",
              fast_path: bool = True) -> OccupancyMap:
    """Decompose the workspace and build the map.

    ``obstacles``: :mod:`obstacles.primitives` shapes or anything with their attribute
    names (the mission's ``SphereSpec`` / ``BoxSpec`` / ``CylinderSpec``);
    ``bounds_m``: (2, 3) or ``None`` for the box around everything + 50 m;
    ``bt_file``: OctoMap ``.bt`` merged in (``map.file``, already resolved);
    ``fast_path``: the clearance-bound prefilter of the FCL backends.
    """
    decomp = decompose(obstacles, resolution_m, bounds_m=bounds_m, bt_file=bt_file)
    return map_from_decomposition(decomp, backend, fast_path=fast_path)


def map_from_spec(obstacles: Iterable[Any], map_spec: Any,
                  backend: str = "auto") -> OccupancyMap:
    """:func:`build_map` from an object with the mission's ``MapSpec`` attributes."""
    return build_map(obstacles, map_spec.resolution_m, bounds_m=map_spec.bounds_m,
                     bt_file=map_spec.file, backend=backend)


def mission_map(obstacles: Iterable[Any], map_spec: Any | None,
                backend: str = "auto") -> OccupancyMap | None:
    """The occupied-cell map of a mission's ``obstacles`` and ``map`` (duck typed; a
    missing ``map`` means the defaults: 1 m cells, bounds around everything), or None
    when there is nothing to guard against (no obstacles and no map file)."""
    obstacles = tuple(obstacles or ())
    if not obstacles and (map_spec is None or getattr(map_spec, "file", None) is None):
        return None
    if map_spec is None:
        return build_map(obstacles, backend=backend)
    return map_from_spec(obstacles, map_spec, backend=backend)
