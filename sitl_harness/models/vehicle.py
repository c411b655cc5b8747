"""The vehicle kinematic model flown by the offline simulator and the SITL harness.

Eq (1) / (20): ``p(k+1) = p(k) + Ts v``, where ``v`` is the velocity setpoint after
constraint (3) (speed bounds, M1, M2: :func:`guidance.limits.apply_limits`) and after
an optional first-order response: ``v_dot = (v_sp - v) / tau`` solved exactly over the
step, with ``|dv/dt| <= max_accel``. ``tau = 0`` and no acceleration bound is the
paper's ideal vehicle, which flies the limited setpoint at once. With a lag, the
position advances with the mean of the old and new velocity (trapezoid).

``VehicleState.flight`` is the rate-limited command the airframe is flying (the
reference of eq 3's rate bounds); ``v_m_s`` is the actual velocity, which lags it.
Limiting against the lagged velocity instead would compound the two and turn the
vehicle at a small fraction of M2.

The model knows nothing about guidance; it only enforces what the airframe can do,
so a MAVLink client that sends arbitrary setpoints to the harness is held to the same
envelope as the companion's own step.

:func:`advance_batch` is the numpy twin of :func:`advance` over a batch axis, for
campaigns that fly B runs in lockstep (tested against :func:`advance` run by run).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from guidance.limits import (
    FlightBatch,
    FlightState,
    RateLimits,
    apply_limits,
    apply_limits_batch,
)


@dataclass(frozen=True)
class VehicleDynamics:
    limits: RateLimits = field(default_factory=RateLimits)
    time_constant_s: float = 0.0
    max_accel_m_s2: float | None = None

    @property
    def ideal(self) -> bool:
        return self.time_constant_s <= 0.0 and self.max_accel_m_s2 is None


@dataclass(frozen=True)
class VehicleState:
    """Position and actual velocity in ENU, and the limited command being flown."""

    p_m: np.ndarray
    v_m_s: np.ndarray
    flight: FlightState

    @classmethod
    def initial(cls, p_m: np.ndarray, speed_m_s: float, mu_rad: float, varpi_rad: float):
        flight = FlightState(float(speed_m_s), float(mu_rad), float(varpi_rad))
        return cls(np.asarray(p_m, dtype=float).copy(), flight.velocity, flight)


def advance(state: VehicleState, v_setpoint: np.ndarray, dt: float,
            dyn: VehicleDynamics) -> VehicleState:
    """Fly ``v_setpoint`` (ENU, m/s) for ``dt`` seconds."""
    flight, _ = apply_limits(state.flight, v_setpoint, dyn.limits, dt)
    v_target = flight.velocity
    if dyn.ideal:
        return VehicleState(state.p_m + dt * v_target, v_target, flight)
    v0 = state.v_m_s
    if dyn.time_constant_s > 0.0:
        v1 = v_target + (v0 - v_target) * math.exp(-dt / dyn.time_constant_s)
    else:
        v1 = v_target
    if dyn.max_accel_m_s2 is not None:
        dv = v1 - v0
        n = float(np.linalg.norm(dv))
        cap = dyn.max_accel_m_s2 * dt
        if n > cap:
            v1 = v0 + dv * (cap / n)
    p1 = state.p_m + 0.5 * dt * (v0 + v1)
    return VehicleState(p1, v1, flight)


def advance_batch(p_m: np.ndarray, v_m_s: np.ndarray, flight: FlightBatch,
                  v_setpoint: np.ndarray, dt: float,
                  dyn: VehicleDynamics) -> tuple[np.ndarray, np.ndarray, FlightBatch]:
    """Batch twin of :func:`advance`: ``B`` vehicles, one ``dt`` and one ``dyn``.

    ``p_m``, ``v_m_s`` and ``v_setpoint`` are ``(B, 3)``; returns the new positions,
    actual velocities and flown :class:`~guidance.limits.FlightBatch`. Row ``b`` equals
    ``advance(VehicleState(p_m[b], v_m_s[b], flight.at(b)), v_setpoint[b], dt, dyn)``
    (``tests/guidance/test_batch_twins.py`` checks it run by run for the ideal vehicle, a time
    constant and an acceleration bound). It exists for campaign throughput; the scalar
    :func:`advance` stays the per-step path of the one-vehicle harness.
    """
    flight, _ = apply_limits_batch(flight, v_setpoint, dyn.limits, dt)
    v_target = flight.velocity
    p0 = np.asarray(p_m, dtype=float)
    if dyn.ideal:
        return p0 + dt * v_target, v_target, flight
    v0 = np.asarray(v_m_s, dtype=float)
    if dyn.time_constant_s > 0.0:
        v1 = v_target + (v0 - v_target) * math.exp(-dt / dyn.time_constant_s)
    else:
        v1 = v_target
    if dyn.max_accel_m_s2 is not None:
        dv = v1 - v0
        n = np.sqrt(dv[:, 0] * dv[:, 0] + dv[:, 1] * dv[:, 1] + dv[:, 2] * dv[:, 2])
        cap = dyn.max_accel_m_s2 * dt
        over = n > cap
        scale = cap / np.where(over, n, 1.0)
        v1 = np.where(over[:, None], v0 + dv * scale[:, None], v1)
    p1 = p0 + 0.5 * dt * (v0 + v1)
    return p1, v1, flight
