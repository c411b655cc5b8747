"""Constraint (3): speed bounds and the M1 / M2 angle-rate bounds (guidance-math §6).

:func:`apply_limits` takes the flown state ``(v, mu, varpi)`` and a commanded velocity
vector and returns the velocity the vehicle can actually fly next step:

1. ``v_c = |c|``, ``mu_c = atan2(c_z, hypot(c_x, c_y))``, ``varpi_c = atan2(c_y, c_x)``;
   since the command is a vector, the canonical angles of step 1 of §6 come for free
   (:func:`canonical_angles` does it for raw eq 14-17 angles).
2. ``v = clip(v_c, v_min + eps, v_max - eps)`` (strict inequalities of eq 3).
3. ``mu += clip(mu_c - mu, +-M1 Ts)``.
4. ``varpi = wrap(varpi + clip(wrap(varpi_c - varpi), +-M2 Ts))`` onto (-pi, pi]; when
   the command is within ``BEHIND_BAND_RAD`` of straight behind, the previous turn sign
   is kept so the vehicle does not dither between left and right turns.
5. A vertical (or zero) command holds the heading; a zero command holds both angles.

Zenith: the heading is singular at ``mu = +-pi/2`` (``varpi_dot = omega_h / cos mu``).
When a heading-rate bound is active, the commanded flight-path angle is kept within
``+-MU_MAX_RAD`` (85 deg) so the M2 bound stays meaningful. Without rate bounds the
command passes through unchanged, as in the paper's ideal vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from guidance.frames import angles, direction, wrap_pi

MU_MAX_RAD = math.radians(85.0)
BEHIND_BAND_RAD = 0.05
_EPS_REL = 1e-9


@dataclass(frozen=True)
class RateLimits:
    """Eq (3). Unlimited rates are ``math.inf``."""

    v_min_m_s: float = 0.1
    v_max_m_s: float = math.inf
    M1_rad_s: float = math.inf  # |flight-path angle rate|
    M2_rad_s: float = math.inf  # |heading rate|

    @property
    def rate_limited(self) -> bool:
        return math.isfinite(self.M1_rad_s) or math.isfinite(self.M2_rad_s)


@dataclass(frozen=True)
class FlightState:
    """Polar form of the flown velocity (eq 1) plus the limiter's turn memory."""

    v_m_s: float
    mu_rad: float  # flight-path angle, up positive
    varpi_rad: float  # heading from +x toward +y
    turn_sign: float = 0.0  # sign of the last heading change (+1 left, -1 right)

    @property
    def velocity(self) -> np.ndarray:
        return self.v_m_s * direction(self.mu_rad, self.varpi_rad)

    @classmethod
    def from_velocity(cls, v: np.ndarray, mu_rad: float = 0.0, varpi_rad: float = 0.0):
        """Angles of ``v``; a zero or vertical ``v`` keeps the given angles / heading."""
        v = np.asarray(v, dtype=float)
        speed = float(np.linalg.norm(v))
        if speed == 0.0:
            return cls(0.0, mu_rad, varpi_rad)
        mu, varpi = angles(v)
        if math.hypot(v[0], v[1]) <= 1e-12 * speed:
            varpi = varpi_rad
        return cls(speed, float(mu), float(varpi))


@dataclass(frozen=True)
class LimitFlags:
    speed: bool = False
    M1: bool = False
    M2: bool = False
    zenith: bool = False

    @property
    def any(self) -> bool:
        return self.speed or self.M1 or self.M2 or self.zenith


def canonical_angles(v: float, mu: float, varpi: float) -> tuple[float, float, float]:
    """§6 step 1 for raw eq 14-17 angles: make ``v >= 0`` and ``|mu| <= pi/2``.

    ``v d(mu, varpi) = (-v) d(-mu, varpi + pi)`` and ``d(mu, varpi) = d(pi - mu, varpi + pi)``.
    """
    if v < 0:
        v, mu, varpi = -v, -mu, varpi + math.pi
    mu = float(wrap_pi(mu))
    if mu > math.pi / 2:
        mu, varpi = math.pi - mu, varpi + math.pi
    elif mu < -math.pi / 2:
        mu, varpi = -math.pi - mu, varpi + math.pi
    return v, mu, float(wrap_pi(varpi))


def apply_limits(
    prev: FlightState, v_cmd: np.ndarray, limits: RateLimits, Ts: float
) -> tuple[FlightState, LimitFlags]:
    """Return the next flown state allowed by eq (3) and which bounds were active."""
    c = np.asarray(v_cmd, dtype=float)
    v_c = float(np.linalg.norm(c))
    eps = _EPS_REL * max(limits.v_max_m_s if math.isfinite(limits.v_max_m_s) else 1.0, 1.0)
    lo = limits.v_min_m_s + eps
    hi = limits.v_max_m_s - eps
    v = min(max(v_c, lo), hi)
    speed_flag = abs(v - v_c) > 2 * eps

    if v_c == 0.0:
        return FlightState(v, prev.mu_rad, prev.varpi_rad, prev.turn_sign), LimitFlags(speed_flag)
    mu_c, varpi_c = (float(a) for a in angles(c))
    if math.hypot(c[0], c[1]) <= 1e-12 * v_c:
        varpi_c = prev.varpi_rad  # vertical command: hold the heading

    zenith = False
    if math.isfinite(limits.M2_rad_s) and abs(mu_c) > MU_MAX_RAD:
        mu_c = math.copysign(MU_MAX_RAD, mu_c)
        zenith = True

    d_mu = mu_c - prev.mu_rad
    max_d_mu = limits.M1_rad_s * Ts
    m1 = abs(d_mu) > max_d_mu
    mu = prev.mu_rad + (math.copysign(max_d_mu, d_mu) if m1 else d_mu)

    d_varpi = float(wrap_pi(varpi_c - prev.varpi_rad))
    if abs(d_varpi) > math.pi - BEHIND_BAND_RAD and prev.turn_sign != 0.0:
        d_varpi = math.copysign(abs(d_varpi), prev.turn_sign)
    max_d_varpi = limits.M2_rad_s * Ts
    m2 = abs(d_varpi) > max_d_varpi
    step = math.copysign(max_d_varpi, d_varpi) if m2 else d_varpi
    varpi = float(wrap_pi(prev.varpi_rad + step))
    turn_sign = math.copysign(1.0, step) if step != 0.0 else prev.turn_sign
    return FlightState(v, mu, varpi, turn_sign), LimitFlags(speed_flag, m1, m2, zenith)
