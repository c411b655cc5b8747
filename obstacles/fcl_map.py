"""The occupied-cell map backed by python-fcl: the swept-step check of §4.2 / eq 27.

docs/spec/guidance-math.md §13: a step is checked by its *swept volume*, the vehicle's sphere (body
radius + safety margin) moved along the step's segment, i.e. a capsule, never by its
end point alone (a fast vehicle would tunnel through a thin wall). Here the capsule is
an ``fcl.Capsule`` (FCL's capsule runs along its local z) rotated onto the segment by
the quaternion ``normalize(1 + z.u, z x u)`` (``(0, 1, 0, 0)`` when ``u = -z``) and
centred at the midpoint, tested with a *static* ``fcl.collide``: the capsule is the
whole swept volume, so there is no time sampling and nothing can tunnel at any speed.
A zero-length step is an ``fcl.Sphere``.

Two structures over the same occupied cells (a
:class:`obstacles.decomposition.CellDecomposition`):

- :class:`FclOcTreeMap`: ``fcl.OcTree(resolution, data)`` built from the OctoMap binary
  stream of the cells (:func:`obstacles.octomap_file.fcl_octree_data`; a list of signed
  bytes, see there). One ``fcl.collide`` per step check, traversal in C++. The
  ``build_map(backend="auto")`` choice (``benchmarks/results/obstacles.md``).
- :class:`FclBoxMap`: ``fcl.Box`` objects in an ``fcl.DynamicAABBTreeCollisionManager``,
  one per occupied cell or (default) per merged box (runs of cells with the same
  union, :attr:`CellDecomposition.merged_occupied_boxes_m`); python-fcl calls a Python
  callback for every broad-phase candidate, so it slows down where many boxes are
  near the step (long steps above all).

python-fcl pitfalls met and how they are handled (all checked against
:mod:`obstacles.brute_force` in ``tests/obstacles``):

- ``fcl.OcTree(r, data)`` with ``bytes`` raises ``OverflowError`` (``std::vector<char>``
  from Python ints, ``char`` signed); it also reads only the data part of a ``.bt``
  (no header), and the resolution passed must be the file's.
- ``fcl.distance`` returns ``-1`` (not 0 or a penetration depth) when the shapes
  overlap; a sphere of radius ``rho`` returns the distance minus ``rho`` and -1 within
  ``rho``, so clearance uses a zero-radius sphere and maps -1 to 0.
- ``fcl.distance`` against an ``fcl.OcTree`` is exact but slow, and slower the bigger
  the map (it walks the children in a fixed order with no initial bound: ~35 us at
  1e3 cells, ~2.4 ms at 1e6). :class:`FclOcTreeMap` therefore answers
  :meth:`clearance_m` with FCL's box manager over the merged boxes (nearest-first
  traversal, ~30 us at any size; the union is the same, so is the distance); the
  octree distance is kept as :meth:`FclOcTreeMap.fcl_distance_m` (tests compare it
  with brute force).
- ``fcl.continuousCollide`` is not used: its default ``CCDC_NAIVE`` solver samples the
  motion at ``num_max_iterations`` poses and tunnels through a thin wall on a long
  step, and the ray-shooting / polynomial solvers are "Invalid continuous collision
  setting" for these shapes. The static capsule test is exact instead.
- Narrow phase of capsule vs box is GJK (libccd), iterative; it has agreed with the
  exact answer on every random and grazing case tested, but the capsule radius is
  still widened by ``FCL_SLACK_M`` so a GJK tolerance can only add false positives.
- ``fcl.defaultCollisionCallback`` stops the broad-phase traversal only when
  ``len(contacts) > num_max_contacts``, i.e. at the *second* colliding box, so a step
  that touches one cell still pays a Python callback and a narrow phase for every
  other candidate; :class:`FclBoxMap` uses its own callback that stops at the first.
- Octree traversal starts at OctoMap's root (``65536 r`` wide) whatever the map's size,
  and every call pays Python-to-C++ conversions (``setTranslation`` alone ~1.4 us: it
  copies through ``numpy.astype``); a hit also builds a Python ``Contact`` even when
  contacts are not requested. The optional fast path
  (:class:`obstacles.clearance_bound.ClearanceBound`) answers far-from-everything
  steps without calling FCL, and never answers "free" wrongly.

Free space: FCL has no query for it, so :meth:`nearest_free_cell` uses
:class:`obstacles.box_index.FreeCellIndex` (exact). The maps are not thread-safe (one
capsule object is reused per query); use one map per thread.
"""

from __future__ import annotations

import math
from typing import Any

import fcl
import numpy as np

from obstacles.box_index import FreeCellIndex
from obstacles.cell_map import CellMap
from obstacles.clearance_bound import ClearanceBound
from obstacles.decomposition import CellDecomposition
from obstacles.octomap_file import fcl_octree_data

FCL_SLACK_M = 1e-6  # capsule radius widening against iterative narrow-phase tolerance


def _xyz(p: Any) -> list[float]:
    v = p.reshape(-1).tolist() if isinstance(p, np.ndarray) else [float(c) for c in p]
    if len(v) != 3:
        raise ValueError(f"expected a 3-vector, got {p!r}")
    return v


def segment_quaternion(dx: float, dy: float, dz: float, length: float
                       ) -> tuple[float, float, float, float]:
    """Quaternion ``(w, x, y, z)`` turning local +z onto the segment direction."""
    ux, uy, uz = dx / length, dy / length, dz / length
    w = 1.0 + uz
    if w < 1e-12:
        return (0.0, 1.0, 0.0, 0.0)
    n = math.sqrt(w * w + ux * ux + uy * uy)
    return (w / n, -uy / n, ux / n, 0.0)


def fcl_octree(decomp: CellDecomposition) -> fcl.OcTree:
    """The occupied cells as an ``fcl.OcTree`` (through the OctoMap binary stream)."""
    return fcl.OcTree(decomp.resolution_m, fcl_octree_data(decomp))


def fcl_box_objects(boxes: np.ndarray) -> list[fcl.CollisionObject]:
    """One ``fcl.CollisionObject(fcl.Box)`` per (N, 2, 3) box."""
    sizes = (boxes[:, 1] - boxes[:, 0]).tolist()
    centres = 0.5 * (boxes[:, 0] + boxes[:, 1])
    return [fcl.CollisionObject(fcl.Box(*s), fcl.Transform(c))
            for s, c in zip(sizes, centres, strict=True)]


def _stop_at_first_hit(o1: fcl.CollisionObject, o2: fcl.CollisionObject,
                       data: fcl.CollisionData) -> bool:
    """Broad-phase callback: narrow phase, and stop the traversal at the first hit."""
    if data.done:
        return True
    fcl.collide(o1, o2, data.request, data.result)
    data.done = bool(data.result.is_collision)
    return data.done


class _FclMap(CellMap):
    """Shared part: fast path, probe shapes, free-cell index (the properties: CellMap)."""

    name = "fcl"

    def __init__(self, decomp: CellDecomposition, fast_path: bool = True) -> None:
        super().__init__(decomp)
        self._n_occ = len(self._occ)
        self.fast_path = fast_path
        self.bound = ClearanceBound(self._occ, decomp.bounds_m,
                                     min_cell_m=decomp.resolution_m)
        b = self.bound
        self._grid = (*b.origin_m.tolist(), 1.0 / b.cell_m, *b.shape, b._flat)
        self.free_index = FreeCellIndex(decomp.free_boxes_m, decomp.resolution_m)
        self._cap = fcl.Capsule(1.0, 1.0)
        self._cap_obj = fcl.CollisionObject(self._cap, fcl.Transform())
        self._sph = fcl.Sphere(1.0)
        self._sph_obj = fcl.CollisionObject(self._sph, fcl.Transform())
        self._pt = fcl.CollisionObject(fcl.Sphere(0.0), fcl.Transform())
        self._req = fcl.CollisionRequest()
        self._res = fcl.CollisionResult()
        self._dreq = fcl.DistanceRequest()
        self._t = np.zeros(3)
        self.fcl_calls = 0  # queries that reached FCL (for the benchmark)

    def _probe(self, x0: float, y0: float, z0: float, x1: float, y1: float, z1: float,
               r: float) -> fcl.CollisionObject:
        """The capsule (or sphere) of the step, placed, with slack on the radius."""
        dx, dy, dz = x1 - x0, y1 - y0, z1 - z0
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        t = self._t
        t[0], t[1], t[2] = 0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (z0 + z1)
        if length < 1e-12:
            self._sph.radius = r + FCL_SLACK_M
            self._sph.computeLocalAABB()
            self._sph_obj.setTranslation(t)
            return self._sph_obj
        cap = self._cap
        cap.radius = r + FCL_SLACK_M
        cap.lz = length
        cap.computeLocalAABB()
        # segment_quaternion, inlined (hot path)
        w = 1.0 + dz / length
        if w < 1e-12:
            q = (0.0, 1.0, 0.0, 0.0)
        else:
            ux, uy = dx / length, dy / length
            k = 1.0 / math.sqrt(w * w + ux * ux + uy * uy)
            q = (w * k, -uy * k, ux * k, 0.0)
        obj = self._cap_obj
        obj.setQuatRotation(q)
        obj.setTranslation(t)
        return obj

    def sweep_hits(self, p0_m: Any, p1_m: Any, radius_m: float) -> bool:
        """Does the sphere of ``radius_m`` swept from ``p0_m`` to ``p1_m`` touch an
        occupied cell? Non-finite input counts as a hit (never send such a step)."""
        try:  # the common case, two (3,) arrays, without the generic conversion
            x0, y0, z0 = p0_m.tolist()
            x1, y1, z1 = p1_m.tolist()
        except (AttributeError, TypeError, ValueError):
            x0, y0, z0 = _xyz(p0_m)
            x1, y1, z1 = _xyz(p1_m)
        r = float(radius_m)
        if not math.isfinite(x0 + y0 + z0 + x1 + y1 + z1 + r) or r < 0.0:
            return True
        if not self._n_occ:
            return False
        if self.fast_path:
            # ClearanceBound.capsule_is_clear, inlined for the grid case (hot path)
            gx0, gy0, gz0, inv, nx, ny, nz, flat = self._grid
            fi = (0.5 * (x0 + x1) - gx0) * inv
            fj = (0.5 * (y0 + y1) - gy0) * inv
            fk = (0.5 * (z0 + z1) - gz0) * inv
            if 0.0 <= fi < nx and 0.0 <= fj < ny and 0.0 <= fk < nz:
                dx, dy, dz = x1 - x0, y1 - y0, z1 - z0
                if flat[(int(fi) * ny + int(fj)) * nz + int(fk)] > (
                        0.5 * math.sqrt(dx * dx + dy * dy + dz * dz) + r):
                    return False
            elif self.bound.capsule_is_clear(x0, y0, z0, x1, y1, z1, r):
                return False
        self.fcl_calls += 1
        return self._collide(self._probe(x0, y0, z0, x1, y1, z1, r))

    def clearance_m(self, p_m: Any, max_range_m: float = math.inf) -> float:
        """Distance to the nearest occupied cell (0 inside); ``inf`` beyond ``max_range_m``.
        A non-finite point has clearance 0 (unknown counts as touching)."""
        x, y, z = _xyz(p_m)
        if not math.isfinite(x + y + z):
            return 0.0
        if not self._n_occ:
            return math.inf
        if self.fast_path and self.bound.lower_bound_m(x, y, z) > max_range_m:
            return math.inf
        self.fcl_calls += 1
        d = self._clearance(x, y, z, float(max_range_m))
        return d if d <= max_range_m else math.inf

    def _point_probe(self, x: float, y: float, z: float) -> fcl.CollisionObject:
        t = self._t
        t[0], t[1], t[2] = x, y, z
        self._pt.setTranslation(t)
        return self._pt

    def nearest_free_cell(self, p_m: Any) -> np.ndarray | None:
        """Centre of the nearest free cell of edge ``resolution_m`` (``None``: no free cell,
        or a non-finite point)."""
        if not math.isfinite(sum(_xyz(p_m))):
            return None
        return self.free_index.nearest(p_m)

    def _collide(self, probe: fcl.CollisionObject) -> bool:
        raise NotImplementedError

    def _clearance(self, x: float, y: float, z: float, max_range_m: float) -> float:
        raise NotImplementedError


def _box_manager(boxes: np.ndarray) -> tuple[fcl.DynamicAABBTreeCollisionManager, list]:
    objects = fcl_box_objects(boxes)
    manager = fcl.DynamicAABBTreeCollisionManager()
    if objects:
        manager.registerObjects(objects)
    manager.setup()
    return manager, objects  # the objects must outlive the manager


def _manager_distance(manager: fcl.DynamicAABBTreeCollisionManager, probe: fcl.CollisionObject,
                      request: fcl.DistanceRequest) -> float:
    data = fcl.DistanceData(request)
    manager.distance(probe, data, fcl.defaultDistanceCallback)
    return max(float(data.result.min_distance), 0.0)


class FclOcTreeMap(_FclMap):
    """Occupied cells in an ``fcl.OcTree``: one C++ traversal per query."""

    name = "fcl_octree"

    def __init__(self, decomp: CellDecomposition, fast_path: bool = True) -> None:
        super().__init__(decomp, fast_path)
        if decomp.n_occupied:
            self.octree = fcl_octree(decomp)
            self._tree_obj = fcl.CollisionObject(self.octree, fcl.Transform())
        # distance: FCL's box manager over the merged boxes (see the module docstring)
        self.distance_manager, self._distance_objects = _box_manager(
            decomp.merged_occupied_boxes_m)

    def _collide(self, probe: fcl.CollisionObject) -> bool:
        res = self._res  # reused: fcl.collide only appends to it, the count is returned
        if res.contacts:
            res.contacts.clear()
        return fcl.collide(probe, self._tree_obj, self._req, res) > 0

    def _clearance(self, x: float, y: float, z: float, max_range_m: float) -> float:
        return _manager_distance(self.distance_manager, self._point_probe(x, y, z), self._dreq)

    def fcl_distance_m(self, p_m: Any) -> float:
        """Clearance by ``fcl.distance`` on the octree (exact, but O(map) slow)."""
        if not self._n_occ:
            return math.inf
        d = fcl.distance(self._point_probe(*_xyz(p_m)), self._tree_obj, self._dreq,
                         fcl.DistanceResult())
        return max(d, 0.0)


class FclBoxMap(_FclMap):
    """Occupied boxes as ``fcl.Box`` objects in a ``DynamicAABBTreeCollisionManager``.

    ``merge_cells=True`` (default): the merged boxes of
    :attr:`~obstacles.decomposition.CellDecomposition.merged_occupied_boxes_m` (same
    union, ~25-30x fewer objects); ``False``: one box per occupied cell.
    """

    name = "fcl_boxes"

    def __init__(self, decomp: CellDecomposition, fast_path: bool = True,
                 merge_cells: bool = True) -> None:
        super().__init__(decomp, fast_path)
        self.merge_cells = merge_cells
        boxes = decomp.merged_occupied_boxes_m if merge_cells else decomp.occupied_boxes_m
        self.n_fcl_boxes = len(boxes)
        self.manager, self._objects = _box_manager(boxes)

    def _collide(self, probe: fcl.CollisionObject) -> bool:
        data = fcl.CollisionData(self._req)
        self.manager.collide(probe, data, _stop_at_first_hit)
        return bool(data.result.is_collision)

    def _clearance(self, x: float, y: float, z: float, max_range_m: float) -> float:
        return _manager_distance(self.manager, self._point_probe(x, y, z), self._dreq)
