"""The re-planner: one vehicle's global plan to the predicted intercept (issue 15).

:class:`Replanner` holds a :class:`~obstacles.planner.PathPlanner` over the free space of
the vehicle's centre (:class:`~obstacles.free_space.FreeSpace` of the mission's
decomposition, radius ``R`` = body radius + ``map.safety_margin``, cells down to
``map.planner.min_cell``) and plans to where the target can be met:
:meth:`~obstacles.planner.PathPlanner.plan_intercept` with the target's track predicted
from the current estimate (:func:`predicted_track`: constant acceleration for
:data:`ACCEL_HORIZON_S`, then constant velocity), over ``map.planner.horizon`` seconds.
It re-plans ``replan_hz`` times per second of engagement time, and at once when the
vehicle is farther than ``2 R + speed * lookahead_s`` from the plan's path (pushed off
by the guard, or the plan was made from elsewhere): docs/spec/guidance-math.md §14.

Synchronous and deterministic: the offline simulator calls :meth:`Replanner.replan` in
its loop; the daemon calls it in its planner process
(companion/daemon/plan_process.py). Its only mutable state is the
latest plan it made (and the count); the free space is built once per map, radius and
cell size and shared read-only through a :class:`FreeSpaceCache`.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from companion.mission.model import MapSpec, Mission, PlannerSpec, VehicleSpec
from companion.navigation.path_mode import STALE_PERIODS, NavMode, PlanningRule, segment_goal
from companion.navigation.world import map_spec
from estimation.target_estimate import TargetEstimate
from obstacles.decomposition import CellDecomposition
from obstacles.free_space import FreeSpace
from obstacles.occupancy import OccupancyMap
from obstacles.plan_path import nearest_point
from obstacles.planner import PathPlanner, Plan, segment_free

__all__ = [
    "ACCEL_HORIZON_S",
    "FreeSpaceCache",
    "Replanner",
    "distance_to_path_m",
    "planning_rule",
    "predicted_track",
    "replanner_for",
    "replanner_from_spec",
]


# the estimate's acceleration is extrapolated this long, then its velocity held: constant
# acceleration over the planner's horizon (a minute) puts a turning target hundreds of
# metres off, through buildings (urban_canyon: 0.6 m/s^2 centripetal, 110 m in 20 s)
ACCEL_HORIZON_S = 2.0


def planning_rule(mission: Mission) -> PlanningRule | None:
    """The step's planning rule of the mission (None: no planner, ``enabled: false``)."""
    spec = map_spec(mission).planner
    return PlanningRule(spec.replan_hz, spec.lookahead_s) if spec.enabled else None


def distance_to_path_m(waypoints_m: np.ndarray, p_m: np.ndarray) -> float:
    """Distance from ``p_m`` to the polyline ``waypoints_m`` ((m, 3); one point: to it)."""
    _, _, q = nearest_point(waypoints_m, p_m)
    return float(np.linalg.norm(np.asarray(p_m, dtype=float).reshape(3) - q))


def predicted_track(estimate: TargetEstimate, lo_m: np.ndarray,
                    hi_m: np.ndarray) -> Callable[[float], np.ndarray]:
    """The target's position at engagement time ``t`` as the planner sees it:
    :func:`estimation.target_estimate.predict` (constant acceleration) up to
    :data:`ACCEL_HORIZON_S` past the estimate, then the velocity reached held, clamped
    into the box ``lo_m``..``hi_m`` (written out: the planner samples it up to 1200 times
    a plan)."""
    t0, p0, v0, a0 = estimate.t_s, estimate.p_m, estimate.v_m_s, estimate.a_m_s2
    ta = ACCEL_HORIZON_S

    def target_at(t: float) -> np.ndarray:
        dt = t - t0
        if dt <= ta:
            p = p0 + dt * v0 + (0.5 * dt * dt) * a0
        else:
            p = p0 + dt * v0 + (ta * (dt - 0.5 * ta)) * a0
        return np.minimum(np.maximum(p, lo_m), hi_m)

    return target_at


class FreeSpaceCache:
    """Free spaces built once per (decomposition, radius, min cell) and shared read-only
    (by the vehicles of one mission, or the runs of one campaign point). Thread-safe:
    a lock around the look-up; the decomposition is kept alive with its entry, so its
    ``id`` cannot be reused while cached. At most ``max_entries`` (oldest dropped)."""

    def __init__(self, max_entries: int = 8) -> None:
        self.max_entries = max_entries
        self._lock = threading.Lock()
        self._entries: dict[tuple[int, float, float], tuple[CellDecomposition, FreeSpace]] = {}
        self.builds = 0

    def get(self, decomp: CellDecomposition, radius_m: float, min_cell_m: float) -> FreeSpace:
        key = (id(decomp), float(radius_m), float(min_cell_m))
        with self._lock:
            hit = self._entries.get(key)
            if hit is not None:
                return hit[1]
            free = FreeSpace.build(decomp, radius_m, min_cell_m)
            self.builds += 1
            if len(self._entries) >= self.max_entries:
                self._entries.pop(next(iter(self._entries)))
            self._entries[key] = (decomp, free)
            return free


@dataclass
class Replanner:
    """Re-plans one vehicle's intercept path (module notes). ``speed_m_s``: the speed the
    step commands (the time to go is the path length over it); ``radius_m``: ``R``."""

    planner: PathPlanner
    spec: PlannerSpec
    speed_m_s: float
    radius_m: float
    plan: Plan | None = None
    plans: int = 0

    @property
    def _box(self) -> tuple[np.ndarray, np.ndarray]:
        """The map's bounds shrunk by ``R`` and a free-space cell (where free cells are)."""
        b = np.asarray(self.planner.free.bounds_m, dtype=float)
        pad = self.radius_m + self.planner.free.min_cell_m
        lo, hi = b[0] + pad, b[1] - pad
        return np.minimum(lo, 0.5 * (b[0] + b[1])), np.maximum(hi, 0.5 * (b[0] + b[1]))

    @property
    def period_s(self) -> float:
        return 1.0 / self.spec.replan_hz

    @property
    def stale_s(self) -> float:
        """A plan's staleness bound (docs/spec/guidance-math.md §14); an estimate farther
        than this from the plan's time is refused by :meth:`replan`."""
        return STALE_PERIODS * self.period_s

    @property
    def stray_m(self) -> float:
        """Farther than this from the plan's path, the vehicle re-plans at once."""
        return 2.0 * self.radius_m + self.speed_m_s * self.spec.lookahead_s

    def due(self, t_s: float, p_V: np.ndarray | None = None) -> bool:
        """A plan is due: none yet, the last one is a period old (engagement time), or
        the vehicle at ``p_V`` has strayed from an OK plan's path."""
        plan = self.plan
        if plan is None or t_s - plan.t_s >= self.period_s - 1e-9:
            return True
        if p_V is None or not plan.ok:
            return False
        return distance_to_path_m(plan.waypoints_m, p_V) > self.stray_m

    def wanted(self, t_s: float, p_V: np.ndarray, target_p_m: np.ndarray,
               prev_mode: NavMode) -> bool:
        """Is a plan of use now? Not while the previous step flew parallel navigation
        and the segment the step checks (to a usable plan's goal, else to the target) is
        clear: the step would not read the plan (docs/spec/guidance-math.md §14). The
        check is the step's own, so the first step it fails on has a fresh plan."""
        if self.plan is None or prev_mode != NavMode.PARALLEL:
            return True
        rule = PlanningRule(self.spec.replan_hz, self.spec.lookahead_s)
        goal = segment_goal(rule, self.plan, t_s, target_p_m)
        return not segment_free(self.planner.occupancy, p_V, goal, self.radius_m)

    def replan(self, t_s: float, p_V: np.ndarray, estimate: TargetEstimate) -> Plan:
        """Plan from ``p_V`` at ``t_s`` to the intercept of the target predicted from
        ``estimate``; the plan becomes :attr:`plan`. Bounded by the planner's own limits
        (a search of at most ``speed * horizon`` of path, a bounded intercept search).

        The predicted track is clamped into the map's bounds (shrunk by ``R``): the free
        space ends there, the map is blank beyond (the guard's open faces), so a target
        that leaves the map is planned to where it leaves it, and parallel navigation
        takes over once the segment to that point is clear."""
        age = t_s - estimate.t_s
        if not abs(age) <= self.stale_s:  # NaN too: a clock mix-up, not an old estimate
            raise ValueError(f"target estimate stamped {estimate.t_s:.3f} s for a plan at "
                             f"{t_s:.3f} s: both must be engagement time")
        target_at = predicted_track(estimate, *self._box)
        plan = self.planner.plan_intercept(np.asarray(p_V, dtype=float), self.speed_m_s,
                                           target_at, t_s, self.spec.horizon_s)
        self.plan = plan
        self.plans += 1
        return plan


def replanner_for(mission: Mission, vehicle: VehicleSpec, occupancy: OccupancyMap,
                  cache: FreeSpaceCache | None = None) -> Replanner | None:
    """The vehicle's re-planner (None: ``map.planner.enabled: false``, or a map without
    its decomposition): :func:`replanner_from_spec` with the mission's ``map`` block."""
    return replanner_from_spec(map_spec(mission), vehicle, occupancy, cache)


def replanner_from_spec(spec: MapSpec, vehicle: VehicleSpec, occupancy: OccupancyMap,
                        cache: FreeSpaceCache | None = None) -> Replanner | None:
    """The re-planner of ``vehicle`` over ``occupancy`` by the ``map`` block ``spec``
    (what the daemon's planner process is given: the mission itself does not pickle).
    ``R`` is the guard's radius; the corners are rounded with the vehicle's turn radius
    ``speed / min(M1, M2)`` where that arc is free."""
    decomp = getattr(occupancy, "decomposition", None)
    if not spec.planner.enabled or not isinstance(decomp, CellDecomposition):
        return None
    radius = vehicle.radius_m + spec.safety_margin_m
    min_cell = spec.planner.min_cell_for(spec.resolution_m)
    cache = FreeSpaceCache() if cache is None else cache
    free = cache.get(decomp, radius, min_cell)
    speed = vehicle.physical_speed_m_s
    assert vehicle.limits is not None  # the loader fills every vehicle's limits
    rate = min(vehicle.limits.M1_rad_s, vehicle.limits.M2_rad_s)
    turn = speed / rate if math.isfinite(rate) and rate > 0 else 0.0
    return Replanner(PathPlanner(free, occupancy, radius, turn_radius_m=turn),
                     spec.planner, speed, radius)
