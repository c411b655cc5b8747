"""Missions built in code, without YAML (the ``mission_factory`` fixture)."""

from __future__ import annotations

import math

import numpy as np

from companion.mission.expressions import compile_expression, constant
from companion.mission.model import GuidanceSpec, Limits, Mission, TargetSpec, VehicleSpec


def make_mission(
    *,
    law: str = "parallel",
    case: int | None = None,
    p_V=(10.0, 47.0, 28.0),
    speed: float = 8.58,
    p_G=(141.0, 150.0, 169.0),
    v_G: float = 6.49,
    target_fpa: str | float = math.pi / 3,
    target_heading: str | float = -math.pi / 7,
    waypoints=(),
    Ts: float = 0.1,
    max_time: float = 1000.0,
    R: float = 0.5,
    M1: float = math.inf,
    M2: float = math.inf,
    v_max: float | None = None,
    los_pitch: str | None = None,
    los_yaw: str | None = None,
    N: float = 3.0,
) -> Mission:
    def angle(a):
        return compile_expression(a) if isinstance(a, str) else constant(a)

    v = VehicleSpec(
        name="v1", position_m=np.array(p_V, dtype=float), speed_m_s=speed,
        heading_rad=None, flight_path_angle_rad=None,
        limits=Limits(0.1, v_max or abs(speed), M1, M2),
        guidance=GuidanceSpec(
            law=law, case=case, N=N,
            los_pitch=compile_expression(los_pitch) if los_pitch else None,
            los_yaw=compile_expression(los_yaw) if los_yaw else None,
        ),
    )
    tg = TargetSpec(np.array(p_G, dtype=float), v_G, angle(target_fpa), angle(target_heading),
                    waypoints_m=tuple(np.array(w, dtype=float) for w in waypoints))
    return Mission("test", (v,), tg, sample_time_s=Ts, max_time_s=max_time, capture_radius_m=R)
