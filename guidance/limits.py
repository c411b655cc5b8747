"""Constraint (3): speed bounds and the M1 / M2 angle-rate bounds (docs/spec/guidance-math.md §6).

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
6. From (near) standstill, ``v <= v_min``, the angles of eq (3) are undefined (a
   hovering multirotor can leave in any direction): the rate bounds start to apply
   once the vehicle moves.

Zenith: the heading is singular at ``mu = +-pi/2`` (``varpi_dot = omega_h / cos mu``),
and literal M2 makes a command "over the top" unreachable: the vehicle would hang
near vertical spinning its heading. Within the band ``|mu| >= MU_MAX_RAD`` (85 deg, of
the flown state or of the command) the limiter therefore uses the other rule §6
allows: it bounds the angle between successive velocity directions by ``M1 Ts`` (a
pitch manoeuvre), rotating along the great circle, so the vehicle can pass over the
top; the heading may jump by up to pi there, which is what the singular coordinates
mean. Outside the band eq (3) holds literally. Without rate bounds the command
passes through unchanged, as in the paper's ideal vehicle.

:func:`apply_limits_batch` is the numpy twin over a batch axis (:class:`FlightBatch`),
for Monte Carlo campaigns that fly B runs in lockstep; ``tests/guidance/test_batch_twins.py``
checks it against :func:`apply_limits` run by run.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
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
        heading = float(varpi)
        if math.hypot(v[0], v[1]) <= 1e-12 * speed:
            heading = float(varpi_rad)
        return cls(speed, float(mu), heading)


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


def at_standstill(flight: FlightState, limits: RateLimits) -> bool:
    """True at (or clipped up to) ``v_min``, where eq (3) leaves the angles free (rule 6)."""
    eps = _EPS_REL * max(limits.v_max_m_s if math.isfinite(limits.v_max_m_s) else 1.0, 1.0)
    return flight.v_m_s <= limits.v_min_m_s + 2.0 * eps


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

    standstill = prev.v_m_s <= lo + eps  # at (or clipped up to) v_min
    if (limits.rate_limited and not standstill
            and max(abs(mu_c), abs(prev.mu_rad)) >= MU_MAX_RAD):
        return _zenith_band(prev, c / v_c, v, limits, Ts, speed_flag)

    d_mu = mu_c - prev.mu_rad
    max_d_mu = math.inf if standstill else limits.M1_rad_s * Ts
    m1 = abs(d_mu) > max_d_mu
    mu = prev.mu_rad + (math.copysign(max_d_mu, d_mu) if m1 else d_mu)

    d_varpi = float(wrap_pi(varpi_c - prev.varpi_rad))
    if abs(d_varpi) > math.pi - BEHIND_BAND_RAD and prev.turn_sign != 0.0:
        d_varpi = math.copysign(abs(d_varpi), prev.turn_sign)
    max_d_varpi = math.inf if standstill else limits.M2_rad_s * Ts
    m2 = abs(d_varpi) > max_d_varpi
    step = math.copysign(max_d_varpi, d_varpi) if m2 else d_varpi
    varpi = float(wrap_pi(prev.varpi_rad + step))
    turn_sign = math.copysign(1.0, step) if step != 0.0 else prev.turn_sign
    return FlightState(v, mu, varpi, turn_sign), LimitFlags(speed_flag, m1, m2)


def _zenith_band(prev: FlightState, u_cmd: np.ndarray, v: float, limits: RateLimits,
                 Ts: float, speed_flag: bool) -> tuple[FlightState, LimitFlags]:
    """Great-circle step of at most ``M1 Ts`` from the flown direction toward ``u_cmd``."""
    u0 = direction(prev.mu_rad, prev.varpi_rad)
    cos_a = float(np.clip(u0 @ u_cmd, -1.0, 1.0))
    angle = math.acos(cos_a)
    max_angle = limits.M1_rad_s * Ts
    clipped = angle > max_angle
    if not clipped:
        u = u_cmd
    else:
        w = u_cmd - cos_a * u0
        n = float(np.linalg.norm(w))
        if n < 1e-12:  # command straight behind: pitch up through the vertical plane
            w = direction(prev.mu_rad + math.pi / 2, prev.varpi_rad)
            n = float(np.linalg.norm(w))
        u = math.cos(max_angle) * u0 + math.sin(max_angle) * (w / n)
    mu, varpi = (float(a) for a in angles(u))
    varpi = float(wrap_pi(varpi))
    if math.hypot(u[0], u[1]) <= 1e-12:
        varpi = prev.varpi_rad
    flags = LimitFlags(speed_flag, M1=clipped, M2=False, zenith=True)
    return FlightState(v, mu, varpi, prev.turn_sign), flags


# --- batch twin ---------------------------------------------------------------------------


@dataclass(frozen=True)
class FlightBatch:
    """The batch form of :class:`FlightState`: each field has shape ``(B,)``."""

    v_m_s: np.ndarray
    mu_rad: np.ndarray
    varpi_rad: np.ndarray
    turn_sign: np.ndarray

    @property
    def velocity(self) -> np.ndarray:
        """``(B, 3)``: row ``b`` is ``self.at(b).velocity``."""
        return self.v_m_s[:, None] * direction(self.mu_rad, self.varpi_rad)

    @classmethod
    def stack(cls, states: Sequence[FlightState]) -> FlightBatch:
        return cls(
            np.array([s.v_m_s for s in states], dtype=float),
            np.array([s.mu_rad for s in states], dtype=float),
            np.array([s.varpi_rad for s in states], dtype=float),
            np.array([s.turn_sign for s in states], dtype=float),
        )

    def at(self, b: int) -> FlightState:
        return FlightState(float(self.v_m_s[b]), float(self.mu_rad[b]),
                           float(self.varpi_rad[b]), float(self.turn_sign[b]))

    def take(self, rows: np.ndarray) -> FlightBatch:
        """The sub-batch of ``rows`` (integer indices or a (B,) bool mask), as copies."""
        return FlightBatch(self.v_m_s[rows], self.mu_rad[rows], self.varpi_rad[rows],
                           self.turn_sign[rows])

    def put(self, rows: np.ndarray, sub: FlightBatch) -> FlightBatch:
        """A copy of this batch with ``rows`` replaced by ``sub`` (the inverse of ``take``)."""
        fields = []
        for name in ("v_m_s", "mu_rad", "varpi_rad", "turn_sign"):
            a = np.array(getattr(self, name), dtype=float)
            a[rows] = getattr(sub, name)
            fields.append(a)
        return FlightBatch(*fields)


def _wrap_pi_exact(a: np.ndarray) -> np.ndarray:
    """Elementwise :func:`guidance.frames.wrap_pi` with its *scalar* semantics.

    The scalar ``wrap_pi`` (what :func:`apply_limits` calls) is ``math.remainder(a, 2 pi)``
    with ``-pi`` sent to ``pi``; the array branch of ``wrap_pi`` computes
    ``remainder(a + pi, 2 pi) - pi`` instead, which rounds differently (by an ulp, and at
    the +-pi boundary by 2 pi). This is CPython's ``m_remainder`` algorithm on arrays:
    ``fmod`` and the complement ``2 pi - m`` are exact, so it is bit for bit
    ``math.remainder``, including the half-way ties (round to the even multiple).
    """
    two_pi = 2.0 * math.pi
    absx = np.abs(a)
    m = np.fmod(absx, two_pi)
    c = two_pi - m
    tie = m - 2.0 * np.fmod(0.5 * (absx - m), two_pi)
    r = np.where(m < c, m, np.where(m > c, -c, tie))
    w = np.copysign(1.0, a) * r
    return np.where(w == -math.pi, math.pi, w)


def _norm3(v: np.ndarray) -> np.ndarray:
    """``|v|`` per row, summed in the order ``np.linalg.norm`` sums one 3-vector."""
    return np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2])


def apply_limits_batch(prev: FlightBatch, v_cmd: np.ndarray, limits: RateLimits,
                       Ts: float) -> tuple[FlightBatch, np.ndarray]:
    """Batch twin of :func:`apply_limits`: ``B`` runs, one ``limits`` and one ``Ts``.

    ``v_cmd`` is ``(B, 3)``. Returns the next :class:`FlightBatch` and a ``(B,)`` bool
    array, True where any bound was active (``LimitFlags.any``). Row ``b`` equals
    ``apply_limits(prev.at(b), v_cmd[b], limits, Ts)`` (``tests/guidance/test_batch_twins.py``
    checks every branch run by run): every branch of the scalar function (zero and
    vertical commands, standstill, the zenith band with its great-circle step, the
    behind band's turn memory) is a mask here. It exists for campaign throughput;
    the scalar form, with its per-call ``math.*``, is what the one-vehicle daemon needs
    on its per-step hot path, so the two are kept side by side rather than merged.
    """
    c = np.asarray(v_cmd, dtype=float)
    p_v = np.asarray(prev.v_m_s, dtype=float)
    p_mu = np.asarray(prev.mu_rad, dtype=float)
    p_varpi = np.asarray(prev.varpi_rad, dtype=float)
    p_turn = np.asarray(prev.turn_sign, dtype=float)
    v_c = _norm3(c)
    eps = _EPS_REL * max(limits.v_max_m_s if math.isfinite(limits.v_max_m_s) else 1.0, 1.0)
    lo = limits.v_min_m_s + eps
    hi = limits.v_max_m_s - eps
    v = np.minimum(np.maximum(v_c, lo), hi)
    speed_flag = np.abs(v - v_c) > 2 * eps

    zero = v_c == 0.0
    mu_c, varpi_c = angles(c)
    vertical = np.hypot(c[:, 0], c[:, 1]) <= 1e-12 * v_c
    varpi_c = np.where(vertical, p_varpi, varpi_c)  # vertical command: hold the heading
    standstill = p_v <= lo + eps

    # eq (3) literally (also computed for the zero / zenith rows, then replaced)
    d_mu = mu_c - p_mu
    max_d_mu = np.where(standstill, math.inf, limits.M1_rad_s * Ts)
    m1 = np.abs(d_mu) > max_d_mu
    mu = p_mu + np.where(m1, np.copysign(max_d_mu, d_mu), d_mu)

    d_varpi = _wrap_pi_exact(varpi_c - p_varpi)
    behind = (np.abs(d_varpi) > math.pi - BEHIND_BAND_RAD) & (p_turn != 0.0)
    d_varpi = np.where(behind, np.copysign(np.abs(d_varpi), p_turn), d_varpi)
    max_d_varpi = np.where(standstill, math.inf, limits.M2_rad_s * Ts)
    m2 = np.abs(d_varpi) > max_d_varpi
    step = np.where(m2, np.copysign(max_d_varpi, d_varpi), d_varpi)
    varpi = _wrap_pi_exact(p_varpi + step)
    turn = np.where(step != 0.0, np.copysign(1.0, step), p_turn)
    active = speed_flag | m1 | m2

    # zero command: hold both angles and the turn memory
    mu = np.where(zero, p_mu, mu)
    varpi = np.where(zero, p_varpi, varpi)
    turn = np.where(zero, p_turn, turn)
    active = np.where(zero, speed_flag, active)

    if limits.rate_limited:
        zen = ~zero & ~standstill & (np.maximum(np.abs(mu_c), np.abs(p_mu)) >= MU_MAX_RAD)
        idx = np.flatnonzero(zen)
        if idx.size:
            mu[idx], varpi[idx] = _zenith_band_batch(
                p_mu[idx], p_varpi[idx], c[idx] / v_c[idx, None], limits, Ts)
            turn[idx] = p_turn[idx]
            active[idx] = True  # LimitFlags.zenith
    return FlightBatch(v, mu, varpi, turn), active


def _zenith_band_batch(p_mu: np.ndarray, p_varpi: np.ndarray, u_cmd: np.ndarray,
                       limits: RateLimits, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Batch twin of :func:`_zenith_band`: the new ``(mu, varpi)`` of the band's rows."""
    u0 = direction(p_mu, p_varpi)
    cos_a = np.clip(u0[:, 0] * u_cmd[:, 0] + u0[:, 1] * u_cmd[:, 1] + u0[:, 2] * u_cmd[:, 2],
                    -1.0, 1.0)
    max_angle = limits.M1_rad_s * Ts
    clipped = np.arccos(cos_a) > max_angle
    u = u_cmd
    ci = np.flatnonzero(clipped)
    if ci.size:  # max_angle < pi here, so finite
        u0c = u0[ci]
        w = u_cmd[ci] - cos_a[ci, None] * u0c
        n = _norm3(w)
        back = n < 1e-12  # command straight behind: pitch up through the vertical plane
        if back.any():
            w[back] = direction(p_mu[ci][back] + math.pi / 2, p_varpi[ci][back])
            n[back] = _norm3(w[back])
        u = u_cmd.copy()
        u[ci] = math.cos(max_angle) * u0c + math.sin(max_angle) * (w / n[:, None])
    mu, varpi = angles(u)
    varpi = _wrap_pi_exact(varpi)
    varpi = np.where(np.hypot(u[:, 0], u[:, 1]) <= 1e-12, p_varpi, varpi)
    return mu, varpi
