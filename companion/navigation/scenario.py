"""The engagement as the mission sets it up: the target's path and each vehicle's start.

Shared by the offline simulator, the lockstep campaign engine, the daemon (its oracle)
and the command line (the SITL harness's initial states), so that all of them fly the
same scenario from the same mission.
"""

from __future__ import annotations

import math

import numpy as np

from companion.mission.model import Mission, VehicleSpec
from guidance.frames import los_angles
from sitl_harness.models.target import TargetTrajectory
from sitl_harness.models.vehicle import VehicleState


class MissionInputError(ValueError):
    """The mission is valid YAML of the format but cannot be flown as written."""

    def __init__(self, key_path: str, reason: str) -> None:
        super().__init__(f"{key_path}: {reason}")
        self.key_path = key_path


class UnsupportedFeature(MissionInputError):
    """A valid mission key that this simulator cannot honour yet (never ignored)."""


def check_supported(mission: Mission) -> None:
    """Refuse keys whose behaviour is not implemented yet rather than ignore them."""
    if mission.arrival not in ("independent", "synchronous"):
        raise UnsupportedFeature("arrival", f"{mission.arrival!r} is not implemented")


def target_trajectory(mission: Mission) -> TargetTrajectory:
    tg = mission.target
    return TargetTrajectory(
        tg.position_m, tg.speed_m_s, mission.sample_time_s,
        mu_fn=tg.flight_path_angle, varpi_fn=tg.heading, waypoints_m=tg.waypoints_m,
    )


def target_path(mission: Mission) -> tuple[int, TargetTrajectory, np.ndarray]:
    """The engagement's step count ``K``, the target's trajectory and its positions at
    steps 0..K ((K + 1, 3), ENU m); a target that cannot be flown as written is a
    :class:`MissionInputError` naming its key."""
    K = math.ceil(mission.max_time_s / mission.sample_time_s - 1e-9)
    traj = target_trajectory(mission)
    try:
        p_G = traj.positions(K + 1)
    except ValueError as exc:
        key = "target.waypoints" if mission.target.waypoints_m else "target"
        raise MissionInputError(key, str(exc)) from None
    return K, traj, p_G


def initial_state(vehicle: VehicleSpec, p_G0: np.ndarray) -> VehicleState:
    """Initial flown state; heading and flight-path angle default to toward the target."""
    xi, th = los_angles(np.asarray(p_G0) - vehicle.position_m)
    mu = vehicle.flight_path_angle_rad if vehicle.flight_path_angle_rad is not None else float(xi)
    varpi = vehicle.heading_rad if vehicle.heading_rad is not None else float(th)
    return VehicleState.initial(vehicle.position_m, vehicle.physical_speed_m_s, mu, varpi)
