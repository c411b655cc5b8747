"""Obstacles: the occupied-cell map behind the paper's obstacle step (§4.2, eq 27).

ENU metres, z up. Modules (imports flow companion -> obstacles, never back):

- :mod:`obstacles.primitives`: sphere / box / z-cylinder, exact distance and box tests;
- :mod:`obstacles.decomposition`: the workspace as an adaptive octree of free and
  occupied cells on OctoMap's grid;
- :mod:`obstacles.octomap_file`: ``.bt`` files (write the cells, read ``map.file``);
- :mod:`obstacles.brute_force`: exact reference answers by scanning every cell;
- :mod:`obstacles.fcl_map`: the maps backed by python-fcl (``OcTree`` and boxes);
- :mod:`obstacles.box_index`, :mod:`obstacles.clearance_bound`: the exact nearest-cell
  index and the conservative fast path they use;
- :mod:`obstacles.occupancy`: the :class:`~obstacles.occupancy.OccupancyMap` protocol
  and :func:`~obstacles.occupancy.build_map` / :func:`~obstacles.occupancy.map_from_spec`.
"""

from obstacles.box_index import FreeCellIndex
from obstacles.brute_force import BruteForceMap
from obstacles.cell_map import CellMap
from obstacles.clearance_bound import ClearanceBound
from obstacles.clearance_field import ClearanceField
from obstacles.decomposition import CellDecomposition, decompose
from obstacles.fcl_map import FclBoxMap, FclOcTreeMap
from obstacles.free_space import FreeSpace
from obstacles.occupancy import OccupancyMap, build_map, map_from_spec, mission_map
from obstacles.octomap_file import write_bt
from obstacles.octomap_read import BtOccupancy, read_bt_occupied
from obstacles.planner import PathPlanner, Plan, PlanStatus, segment_free
from obstacles.primitives import Box, Cylinder, Sphere, primitive_from_spec

__all__ = [
    "Box",
    "BruteForceMap",
    "BtOccupancy",
    "CellDecomposition",
    "CellMap",
    "ClearanceBound",
    "ClearanceField",
    "Cylinder",
    "FclBoxMap",
    "FclOcTreeMap",
    "FreeCellIndex",
    "FreeSpace",
    "OccupancyMap",
    "PathPlanner",
    "Plan",
    "PlanStatus",
    "Sphere",
    "build_map",
    "decompose",
    "map_from_spec",
    "mission_map",
    "primitive_from_spec",
    "read_bt_occupied",
    "segment_free",
    "write_bt",
]
