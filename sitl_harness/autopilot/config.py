"""The simulated autopilot's settings (:class:`AutopilotConfig`): dialect, identity, origin,
the vehicle's mission limits and the physics and protocol timing. Nothing here knows
about missions or sockets; ``sitl_harness.server`` fills it in from the mission."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from guidance.geodesy import GeodeticOrigin
from guidance.limits import RateLimits


@dataclass(frozen=True)
class AutopilotConfig:
    """Everything the core needs; nothing here knows about missions or sockets."""

    dialect: str = "px4"  # "px4" | "ardupilot"
    system_id: int = 1
    component_id: int = 1
    origin: GeodeticOrigin = field(
        default_factory=lambda: GeodeticOrigin(47.397742, 8.545594, 488.0))
    limits: RateLimits = field(default_factory=RateLimits)  # the vehicle's mission limits
    time_constant_s: float = 0.3  # first-order velocity response
    max_accel_m_s2: float | None = 8.0
    physics_dt_s: float = 0.01
    max_steps_per_tick: int = 50  # bounded work per tick(); older time is skipped
    max_yaw_rate_rad_s: float = math.radians(90.0)
    position_gain_1_s: float = 1.0  # position setpoints, RTL: v = k (p_sp - p)
    rtl_speed_m_s: float = 5.0
    ground_z_m: float = 0.0  # ENU height of the ground
    retry_window_s: float = 2.0  # command de-duplication window
    stream_min_s: float = 0.9  # PX4: setpoints must have streamed this long ...
    stream_max_gap_s: float = 0.5  # ... with no gap above this (> 2 Hz)
    attitude_filter_s: float = 0.05  # low-pass on the acceleration used for attitude

    def __post_init__(self) -> None:
        if self.dialect not in ("px4", "ardupilot"):
            raise ValueError(f"dialect must be 'px4' or 'ardupilot', got {self.dialect!r}")
        if not 1 <= self.system_id <= 255 or not 1 <= self.component_id <= 255:
            raise ValueError("system and component ids must be in 1..255")
        if not self.physics_dt_s > 0:
            raise ValueError("physics_dt_s must be > 0")
