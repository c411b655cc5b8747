"""Typed, validated mission (the in-memory form of ``docs/spec/mission-format.md``).

Everything here is already converted to the internal convention: positions and
bounds in the paper's ENU frame (z up, see ``guidance.frames``), SI units, radians.
The loader (``companion.mission.loader``, through ``companion.mission.building``) is
the only producer of these objects.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion.mission.expressions import Expression
from guidance.limits import RateLimits as Limits  # constraint (3); unlimited = math.inf

LAWS = ("parallel", "ppn", "apn", "pure_pursuit")


@dataclass(frozen=True)
class Dynamics:
    """How the simulated vehicle follows velocity setpoints."""

    time_constant_s: float = 0.0  # first-order velocity lag; 0 = ideal (the paper)
    max_accel_m_s2: float | None = None  # None = unlimited


@dataclass(frozen=True)
class GuidanceSpec:
    law: str = "parallel"  # one of LAWS
    case: int | None = None  # None = "auto" (vector form); 1..4 = Table 1 literal branch
    los_pitch: Expression | None = None  # commanded LOS pitch xi_L (expression of k, t)
    los_yaw: Expression | None = None  # commanded LOS yaw vartheta_L (expression of k, t)
    N: float = 3.0  # ppn / apn navigation constant
    predictive: bool = False  # parallel only: aim where the estimated acceleration takes it


@dataclass(frozen=True)
class VehicleSpec:
    name: str
    position_m: np.ndarray  # ENU, shape (3,)
    speed_m_s: float  # signed as written (negative only with case 3 / 4)
    heading_rad: float | None  # None = toward the target
    flight_path_angle_rad: float | None  # None = toward the target
    radius_m: float = 0.5
    dynamics: Dynamics = field(default_factory=Dynamics)
    limits: Limits | None = None  # always filled in by the loader
    guidance: GuidanceSpec = field(default_factory=GuidanceSpec)

    @property
    def physical_speed_m_s(self) -> float:
        return abs(self.speed_m_s)


@dataclass(frozen=True)
class MeasurementSpec:
    rate_hz: float | None = None  # None = every step
    position_sigma_m: float = 0.0
    velocity_sigma_m_s: float = 0.0
    dropouts_s: tuple[tuple[float, float], ...] = ()
    seed: int = 0

    @property
    def is_perfect(self) -> bool:
        return (
            self.rate_hz is None
            and self.position_sigma_m == 0.0
            and self.velocity_sigma_m_s == 0.0
            and not self.dropouts_s
        )


@dataclass(frozen=True)
class TargetSpec:
    position_m: np.ndarray  # ENU, shape (3,)
    speed_m_s: float
    flight_path_angle: Expression  # of k, t; ENU convention whatever the frame
    heading: Expression
    waypoints_m: tuple[np.ndarray, ...] = ()  # ENU; non-empty replaces the two angles
    measurement: MeasurementSpec = field(default_factory=MeasurementSpec)


@dataclass(frozen=True)
class SphereSpec:
    center_m: np.ndarray
    radius_m: float


@dataclass(frozen=True)
class BoxSpec:
    center_m: np.ndarray
    size_m: np.ndarray  # edge lengths along ENU x, y, z


@dataclass(frozen=True)
class CylinderSpec:
    center_m: np.ndarray
    radius_m: float
    height_m: float  # along the vertical axis


ObstacleSpec = SphereSpec | BoxSpec | CylinderSpec


@dataclass(frozen=True)
class PlannerSpec:
    """``map.planner``: the global planner over the free cells and the two modes of the
    step (docs/spec/guidance-math.md §14). ``enabled: false`` leaves the reactive guard
    alone, exactly as before the planner existed."""

    enabled: bool = True
    replan_hz: float = 2.0  # re-plans per second of engagement time
    lookahead_s: float = 1.0  # path following aims this many seconds of flight ahead
    min_cell_m: float | None = None  # finest free-space cell; None = map.resolution / 4
    horizon_s: float = 60.0  # the intercept is searched this far ahead

    def min_cell_for(self, resolution_m: float) -> float:
        """The finest free-space cell edge for a map of ``resolution_m``."""
        return resolution_m / 4.0 if self.min_cell_m is None else self.min_cell_m


@dataclass(frozen=True)
class MapSpec:
    resolution_m: float = 1.0
    bounds_m: np.ndarray | None = None  # ENU [[min xyz], [max xyz]]; None = around objects + 50 m
    file: Path | None = None  # resolved against the mission file's folder
    safety_margin_m: float = 1.0
    detection_range_m: float = 30.0
    planner: PlannerSpec = field(default_factory=PlannerSpec)


@dataclass(frozen=True)
class LinkSpec:
    backend: str = "pymavlink"
    origin: tuple[float, float, float] = (47.397742, 8.545594, 488.0)  # lat deg, lon deg, alt m
    vehicle_url: str = "udpin://0.0.0.0:14540"
    target_url: str = "udpin://0.0.0.0:14560"
    autopilot: str = "px4"
    target_system_id: int = 2
    setpoint_rate_hz: float = 50.0
    target_timeout_s: float = 1.0
    target_lost_action: str = "hold"
    target_lost_grace_s: float = 10.0
    signing_key: bytes | None = field(default=None, repr=False)  # never printed


@dataclass(frozen=True)
class GeofenceSpec:
    bounds_m: np.ndarray  # ENU [[min xyz], [max xyz]]
    action: str = "hold"


@dataclass(frozen=True)
class Mission:
    name: str
    vehicles: tuple[VehicleSpec, ...]
    target: TargetSpec
    frame: str = "enu"  # the frame the file was written in
    sample_time_s: float = 0.05
    max_time_s: float = 300.0
    capture_radius_m: float = 1.0
    arrival: str = "independent"
    obstacles: tuple[ObstacleSpec, ...] = ()
    map: MapSpec | None = None
    link: LinkSpec = field(default_factory=LinkSpec)
    geofence: GeofenceSpec | None = None
    source: Path | None = None
    given_keys: frozenset[str] = frozenset()  # dotted key paths present in the file
    # what the loader found risky but not wrong ("link.signing_key: <file> is readable by
    # other users (chmod 600)"); `parnav validate` prints them, --strict refuses them
    warnings: tuple[str, ...] = ()

    def vehicle_system_ids(self) -> tuple[int, ...]:
        """MAVLink system id of each vehicle over MAVLink: 1, 2, 3, ... in file order,
        skipping ``link.target_system_id`` (the format has no per-vehicle id key; one
        vehicle is system 1, as an autopilot's default)."""
        ids: list[int] = []
        n = 1
        while len(ids) < len(self.vehicles):
            if n != self.link.target_system_id:
                ids.append(n)
            n += 1
        return tuple(ids)
