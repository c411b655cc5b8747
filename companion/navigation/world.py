"""The mission's obstacles as the navigation step sees them: the occupied-cell map and
each vehicle's collision guard (docs/spec/guidance-math.md §13; ``obstacles`` and ``map`` keys of
docs/spec/mission-format.md). Built once per mission, shared by the offline simulator, the SITL
harness's contact check and the daemon."""

from __future__ import annotations

import numpy as np

from companion.mission.model import MapSpec, Mission, VehicleSpec
from obstacles.avoidance import Guard, GuardConfig
from obstacles.braking import BrakeModel
from obstacles.occupancy import OccupancyMap, mission_map


def map_spec(mission: Mission) -> MapSpec:
    return mission.map if mission.map is not None else MapSpec()


def occupancy_for(mission: Mission, backend: str = "auto") -> OccupancyMap | None:
    """The occupied-cell map of the mission (None without obstacles or a map file)."""
    return mission_map(mission.obstacles, mission.map, backend=backend)


def brake_model(vehicle: VehicleSpec, sample_time_s: float) -> BrakeModel:
    """How the vehicle brakes (:mod:`obstacles.braking`): its lag and acceleration bound
    from ``dynamics``, to ``v_min``, integrated at ``sample_time_s``."""
    dyn = vehicle.dynamics
    assert vehicle.limits is not None  # the loader fills every vehicle's limits
    return BrakeModel(dyn.time_constant_s, dyn.max_accel_m_s2, vehicle.limits.v_min_m_s,
                      sample_time_s)


def guard_for(mission: Mission, vehicle: VehicleSpec, occupancy: OccupancyMap | None,
              lagged: bool | None = None, stop_time: float = 0.0,
              time_budget_s: float | None = None,
              sample_time_s: float | None = None) -> Guard | None:
    """A vehicle's guard: radius = body radius + ``map.safety_margin``, the stop margin
    of :func:`brake_model` (at ``sample_time_s``, default the mission's).

    ``lagged`` (default: the vehicle model has a lag or an acceleration bound) turns on
    the lag fan; the daemon, flying a real autopilot, always passes True, its
    loop's delay as ``stop_time`` (added to the braking) and a ``time_budget_s`` below
    its loop period. With a ``geofence`` the guard keeps the vehicle inside it as it
    keeps it above the floor (its faces are walls: a vehicle inside never gets a
    setpoint whose swept step, lag and stop margin leave it)."""
    if occupancy is None:
        return None
    spec = map_spec(mission)
    dyn = vehicle.dynamics
    if lagged is None:
        lagged = dyn.time_constant_s > 0.0 or dyn.max_accel_m_s2 is not None
    cfg = GuardConfig(
        radius_m=vehicle.radius_m + spec.safety_margin_m,
        detection_range_m=spec.detection_range_m,
        stop_time_s=stop_time,
        brake=brake_model(vehicle, mission.sample_time_s if sample_time_s is None
                          else sample_time_s),
        lagged=lagged,
        time_budget_s=time_budget_s,
        keep_in_m=None if mission.geofence is None else _box(mission.geofence.bounds_m),
    )
    return Guard(occupancy, cfg)


def _box(bounds_m: np.ndarray) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    lo, hi = (tuple(float(x) for x in row) for row in np.asarray(bounds_m, dtype=float))
    return (lo[0], lo[1], lo[2]), (hi[0], hi[1], hi[2])


def body_contact(occupancy: OccupancyMap, radius_m: float, p0_m: np.ndarray,
                 p1_m: np.ndarray) -> tuple[bool, float]:
    """One flown segment against the map, the definitions of docs/spec/cli.md's figures: does the
    body (``radius_m``, no safety margin) swept from ``p0_m`` to ``p1_m`` touch an
    occupied cell (a collision), and its clearance at ``p1_m`` (body surface to the
    nearest occupied cell, 0 when touching, rounded to the micrometre)."""
    hit = occupancy.sweep_hits(p0_m, p1_m, radius_m)
    return hit, round(max(occupancy.clearance_m(p1_m) - radius_m, 0.0), 6)
