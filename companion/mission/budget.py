"""What a mission will cost before anything is built: its :class:`FlightBudget`.

``docs/spec/mission-format.md`` ("Budgets") documents every bound of this module and
why it is there. The loader refuses a mission past any of them (exit 2, naming the
key to change), and ``parnav validate`` prints the budget of a mission it accepts.

Everything here is an *estimate computed from the mission's numbers*, never by
building what it estimates: the cell count of the obstacle map comes from the
geometry of the obstacles and the resolution (:func:`map_cell_bound`, an upper bound
on the leaves of :func:`obstacles.decomposition.decompose`), so a map of 1e12 cells is
refused in microseconds instead of allocating gigabytes first. The memory and log
figures multiply the counts by per-item sizes measured on this code base (constants
below, each with where it comes from); they are orders of magnitude, good enough to
refuse a mission that would exhaust a machine, not an accounting.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from companion.mission.model import Mission
from obstacles.decomposition import (
    KEY_ORIGIN,
    TOL_M,
    TREE_DEPTH,
    default_bounds_m,
    snap_bounds_keys,
)
from obstacles.octomap_read import read_bt_occupied
from obstacles.primitives import Box, Cylinder, Primitive, Sphere, primitives_from_specs

__all__ = [
    "BYTES_PER_MAP_CELL",
    "BYTES_PER_MEASUREMENT",
    "BYTES_PER_STEP",
    "LOG_BYTES_PER_VEHICLE_STEP",
    "MAP_BASE_BYTES",
    "MAX_LOG_BYTES",
    "MAX_MAP_CELLS",
    "MAX_MEASUREMENTS",
    "MAX_MEASUREMENT_RATE_HZ",
    "MAX_MEMORY_BYTES",
    "MAX_STEPS",
    "FlightBudget",
    "flight_budget",
    "map_cell_bound",
]

# ------------------------------------------------------------------ the bounds
MAX_STEPS = 1_000_000  # max_time / sample_time: 14 h at 20 Hz, far past any battery
MAX_MEASUREMENT_RATE_HZ = 1000.0  # target.measurement.rate_hz: no tracker samples faster
MAX_MEASUREMENTS = 2_000_000  # rate_hz x max_time: 2x the step bound
MAX_MAP_CELLS = 20_000_000  # upper bound of the map's cells: about 1.2 GB and 30 s to build
MAX_MEMORY_BYTES = 4 * 1024**3  # the whole estimate: 4 GiB, a small machine's share
MAX_LOG_BYTES = 2 * 1024**3  # steps x vehicles x row size: 2 GiB of CSV / JSONL

# ------------------------------------------------------------ per-item sizes
# a CSV row of `parnav simulate --log` is about 260 B, a flight.jsonl step record of the
# daemon about 500 B: the larger, rounded up
LOG_BYTES_PER_VEHICLE_STEP = 600
# per step and per body (each vehicle and the target): the target trajectory (3 floats),
# the simulator's state and result rows (about 40 floats), numpy overheads
BYTES_PER_STEP = 512
# one measurement held by the measurement model's cache (6 floats + the sample)
BYTES_PER_MEASUREMENT = 128
# per cell of the estimate (map_cell_bound): the decomposition with its FCL octree node,
# merged box and nearest-free index entry, and the (cell, obstacle) pairs of the build.
# Measured growth of peak RSS of obstacles.occupancy.mission_map over city_block.yaml at
# 1, 0.5 and 0.25 m: 104, 181, 639 MB for estimates of 0.57, 2.6, 10.5 million cells,
# so at most 64 B per estimated cell above a fixed part (the clearance grid, whose size
# is capped by obstacles.clearance_bound.MAX_CELLS): twice that, plus the fixed part
BYTES_PER_MAP_CELL = 128
MAP_BASE_BYTES = 100 * 1024**2

_SQRT3 = math.sqrt(3.0)


@dataclass(frozen=True)
class FlightBudget:
    """The counts a mission implies and what they cost (estimates, see the module)."""

    steps: int  # guidance steps: ceil(max_time / sample_time)
    vehicles: int
    measurement_rate_hz: float  # target.measurement.rate_hz, or 1 / sample_time
    measurements: int  # target samples over max_time
    map_cells: int  # upper bound of the obstacle map's cells (0: no map)
    map_file_voxels: int  # occupied leaves of map.file (0: no file)
    memory_bytes: int
    log_bytes: int
    # steps of the companion daemon, which steps at link.setpoint_rate_hz, not sample_time
    link_steps: int = 0

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: every count, the estimates, and the bound each is held to."""
        return {
            "steps": self.steps,
            "link_steps": self.link_steps,
            "vehicles": self.vehicles,
            "measurement_rate_hz": self.measurement_rate_hz,
            "measurements": self.measurements,
            "map_cells_max": self.map_cells,
            "map_file_voxels": self.map_file_voxels,
            "memory_bytes": self.memory_bytes,
            "log_bytes": self.log_bytes,
            "limits": {
                "steps": MAX_STEPS,
                "measurement_rate_hz": MAX_MEASUREMENT_RATE_HZ,
                "measurements": MAX_MEASUREMENTS,
                "map_cells_max": MAX_MAP_CELLS,
                "memory_bytes": MAX_MEMORY_BYTES,
                "log_bytes": MAX_LOG_BYTES,
            },
        }

    def problems(self) -> list[tuple[tuple[str | int, ...], str]]:
        """``(key path, message)`` for every bound this budget exceeds; the key is the
        one to change (``max_time`` for the step count, ``map.resolution`` for cells)."""
        out: list[tuple[tuple[str | int, ...], str]] = []
        if self.steps > MAX_STEPS:
            out.append((("max_time",), f"max_time / sample_time is {self.steps:.3g} steps; "
                        f"at most {MAX_STEPS:,} are allowed"))
        if self.link_steps > MAX_STEPS:
            out.append((("link", "setpoint_rate_hz"),
                        f"setpoint_rate_hz x max_time is {self.link_steps:.3g} daemon steps; "
                        f"at most {MAX_STEPS:,} are allowed"))
        if self.measurement_rate_hz > MAX_MEASUREMENT_RATE_HZ:
            out.append((("target", "measurement", "rate_hz"),
                        f"{self.measurement_rate_hz:g} Hz is above the bound of "
                        f"{MAX_MEASUREMENT_RATE_HZ:g} Hz"))
        elif self.measurements > MAX_MEASUREMENTS:
            out.append((("target", "measurement", "rate_hz"),
                        f"rate_hz x max_time is {self.measurements:.3g} measurements; at most "
                        f"{MAX_MEASUREMENTS:,} are allowed"))
        if self.map_cells > MAX_MAP_CELLS:
            out.append((("map", "resolution"),
                        f"the obstacle map would have up to {self.map_cells:.3g} cells; at most "
                        f"{MAX_MAP_CELLS:,} are allowed (a coarser resolution or smaller "
                        "bounds)"))
        if self.memory_bytes > MAX_MEMORY_BYTES:
            out.append(((), f"the flight needs about {_gib(self.memory_bytes)} of memory; at "
                        f"most {_gib(MAX_MEMORY_BYTES)} are allowed"))
        if self.log_bytes > MAX_LOG_BYTES:
            out.append((("max_time",), f"the step log would be about {_gib(self.log_bytes)}; "
                        f"at most {_gib(MAX_LOG_BYTES)} are allowed"))
        return out


def _gib(n: int) -> str:
    return f"{n / 1024**3:.3g} GiB"


def _count(x: float) -> int:
    """A non-negative float count as an int, saturating (inf -> a huge int)."""
    if not math.isfinite(x):
        return 10**18
    return int(min(max(math.ceil(x), 0), 10**18))


def flight_budget(mission: Mission, voxel_boxes_m: np.ndarray | None = None) -> FlightBudget:
    """The :class:`FlightBudget` of a built mission.

    ``voxel_boxes_m``: the occupied leaves of ``map.file`` if the caller has read them
    already (the loader does); otherwise the file is read here (``OSError`` or
    ``ValueError`` if it cannot be).
    """
    # the validation's count (a ratio a hair above an integer is that integer)
    steps = _count(mission.max_time_s / mission.sample_time_s - 1e-9)
    link_steps = _count(mission.max_time_s * mission.link.setpoint_rate_hz - 1e-9)
    n_vehicles = len(mission.vehicles)
    rate = mission.target.measurement.rate_hz
    rate_hz = float(rate) if rate is not None else 1.0 / mission.sample_time_s
    measurements = _count(rate_hz * mission.max_time_s) + 1
    spec = mission.map
    if voxel_boxes_m is None and spec is not None and spec.file is not None:
        voxel_boxes_m = read_bt_occupied(spec.file).boxes_m
    vox = np.zeros((0, 2, 3)) if voxel_boxes_m is None else np.asarray(voxel_boxes_m, float)
    has_map = (bool(mission.obstacles) or len(vox) > 0
               or (spec is not None and spec.file is not None))
    cells = 0
    if has_map:
        resolution = spec.resolution_m if spec is not None else 1.0
        bounds = spec.bounds_m if spec is not None else None
        cells = map_cell_bound(primitives_from_specs(mission.obstacles), resolution, bounds,
                               vox.reshape(-1, 2, 3))
    memory = (steps * (n_vehicles + 1) * BYTES_PER_STEP
              + min(measurements, 10**15) * BYTES_PER_MEASUREMENT
              + (MAP_BASE_BYTES + cells * BYTES_PER_MAP_CELL if has_map else 0))
    return FlightBudget(
        steps=steps,
        vehicles=n_vehicles,
        measurement_rate_hz=rate_hz,
        measurements=measurements,
        map_cells=cells,
        map_file_voxels=len(vox),
        memory_bytes=memory,
        # a row per step and vehicle: the simulator's per sample, the daemon's per setpoint
        log_bytes=max(steps, link_steps) * n_vehicles * LOG_BYTES_PER_VEHICLE_STEP,
        link_steps=link_steps,
    )


# ------------------------------------------------------------- map cell count


def map_cell_bound(shapes: Sequence[Primitive], resolution_m: float, bounds_m: Any,
                   voxel_boxes_m: np.ndarray) -> int:
    """An upper bound on the cells (free and occupied leaves) of
    :func:`obstacles.decomposition.decompose` for these arguments, without building it.

    The octree splits a cell only when an obstacle meets it without containing it (or
    when a cell inside an obstacle crosses the workspace's edge), and every leaf is
    one of the 8 children of a split cell, so ``leaves <= 1 + 8 * sum(split cells)``
    over the levels. At level ``L`` (cell edge ``s = 2**L r``) the cells an obstacle
    splits meet its boundary, so they lie within ``sqrt(3) s`` of it: at most the
    volume of that shell over ``s**3``, and at most the cells of the obstacle's
    bounding box. Raises ``ValueError`` when the bounds do not fit OctoMap's key range
    at this resolution (the decomposition would refuse them too).
    """
    r = float(resolution_m)
    vox = np.asarray(voxel_boxes_m, float).reshape(-1, 2, 3)
    if bounds_m is None:
        bounds_m = default_bounds_m(list(shapes), vox)
    ws_lo, ws_hi = snap_bounds_keys(bounds_m, r)
    ws = np.stack([ws_lo, ws_hi]).astype(float)  # key units from here on
    shells = _Shells(shapes)
    # every obstacle's bounding box in key units, in the order of _Shells
    boxes = np.array([s.aabb_m / r + KEY_ORIGIN for s in shells.shapes], float).reshape(-1, 2, 3)
    vk = vox / r + KEY_ORIGIN
    voxels = _VoxelSplit(vk, ws)
    total = 0.0
    for level in range(1, TREE_DEPTH + 1):
        size = float(1 << level)
        split = 0.0
        if len(boxes):
            in_box = _box_cells(boxes, ws, size, TOL_M / r)
            split += float(np.sum(np.minimum(in_box, shells.cells(size * r))))
        split += _edge_cells(boxes, ws, size) + _edge_cells(vk, ws, size)
        split += voxels.split(level)
        # and never more than the level's cells overlapping the workspace
        total += min(split, float(np.prod(_axis_cells(ws[0], ws[1] - 1.0, size, 0.0))))
    return _count(1 + 8 * total)


def _axis_cells(lo: np.ndarray, hi: np.ndarray, size: float, tol: float) -> np.ndarray:
    """Per axis, the level cells (edge ``size``, aligned to 0) meeting closed [lo, hi]."""
    n = np.floor((hi + tol) / size) - np.ceil((lo - tol) / size) + 2
    return np.maximum(n, 0.0)


def _box_cells(boxes: np.ndarray, ws: np.ndarray, size: float, tol: float) -> np.ndarray:
    """Per (K, 2, 3) box, the level cells meeting it inside the workspace."""
    lo, hi = np.maximum(boxes[:, 0], ws[0]), np.minimum(boxes[:, 1], ws[1])
    n = np.prod(_axis_cells(lo, hi, size, tol), axis=1)
    return np.where(np.all(hi >= lo, axis=1), n, 0.0)


def _edge_cells(boxes: np.ndarray, ws: np.ndarray, size: float) -> float:
    """Cells inside an obstacle that cross the workspace's edge (kept, split, until
    they fit): at most the level cells on the workspace faces each box reaches."""
    if not len(boxes):
        return 0.0
    lo, hi = np.maximum(boxes[:, 0], ws[0]), np.minimum(boxes[:, 1], ws[1])
    keep = np.all(hi >= lo, axis=1)
    out_lo = boxes[keep, 0] <= ws[0]
    out_hi = boxes[keep, 1] >= ws[1]
    if not np.any(out_lo | out_hi):
        return 0.0
    n = _axis_cells(lo[keep], hi[keep], size, 0.0)
    faces = out_lo.astype(float) + out_hi.astype(float)  # (K, 3): faces reached per axis
    others = np.stack([n[:, 1] * n[:, 2], n[:, 0] * n[:, 2], n[:, 0] * n[:, 1]], axis=1)
    return float(np.sum(faces * others))


class _Shells:
    """Volume of the points within ``sqrt(3) s`` of each shape's boundary, over ``s**3``
    (vectorised over the shapes, spheres first, then boxes, then cylinders)."""

    def __init__(self, shapes: Sequence[Primitive]) -> None:
        sph = [x for x in shapes if isinstance(x, Sphere)]
        box = [x for x in shapes if isinstance(x, Box)]
        cyl = [x for x in shapes if isinstance(x, Cylinder)]
        self.shapes: list[Primitive] = [*sph, *box, *cyl]
        self.sph_r = np.array([x.radius_m for x in sph], float)
        self.box_s = np.array([x.size_m for x in box], float).reshape(-1, 3)
        self.cyl_rh = np.array([(x.radius_m, x.height_m) for x in cyl], float).reshape(-1, 2)

    def cells(self, s: float) -> np.ndarray:
        d = _SQRT3 * s + TOL_M
        r = self.sph_r
        sph = 4.0 / 3.0 * math.pi * ((r + d) ** 3 - np.maximum(r - d, 0.0) ** 3)
        b = self.box_s
        box = np.prod(b + 2 * d, axis=1) - np.prod(np.maximum(b - 2 * d, 0.0), axis=1)
        cr, ch = self.cyl_rh[:, 0], self.cyl_rh[:, 1]
        inner = np.maximum(cr - d, 0.0) ** 2 * np.maximum(ch - 2 * d, 0.0)
        cyl = math.pi * ((cr + d) ** 2 * (ch + 2 * d) - inner)
        return np.concatenate([sph, box, cyl]) / s**3


class _VoxelSplit:
    """Level cells that file voxels (key units, open overlap) partly cover, level by level.

    A voxel that fits in one level cell splits at most that cell, and neighbouring
    voxels share it: those are counted once (unique cells); a bigger voxel covers its
    interior cells whole, so only the cells on its faces can be split.
    """

    def __init__(self, vk: np.ndarray, ws: np.ndarray) -> None:
        lo, hi = np.maximum(vk[:, 0], ws[0]), np.minimum(vk[:, 1], ws[1])
        keep = np.all(hi > lo, axis=1)
        self.lo, self.hi = lo[keep], hi[keep]
        self.small = np.zeros(len(self.lo), bool)
        self.cells = np.zeros((0, 3), np.int64)  # unique level cells of the small voxels

    def split(self, level: int) -> float:
        if not len(self.lo):
            return 0.0
        size = float(1 << level)
        first = np.floor(self.lo / size + 1e-9)
        n = np.ceil(self.hi / size - 1e-9) - first
        small = np.all(n <= 1.0, axis=1)
        new = small & ~self.small
        self.small = small
        cells = np.concatenate([self.cells >> 1, first[new].astype(np.int64)])
        if len(cells):
            code = cells[:, 0] | (cells[:, 1] << 20) | (cells[:, 2] << 40)
            _, first_of = np.unique(code, return_index=True)
            cells = cells[first_of]
        self.cells = cells
        big = n[~small]
        inner = np.maximum(big - 2, 0.0)
        return float(len(cells) + np.sum(np.prod(big, axis=1) - np.prod(inner, axis=1)))
