"""Checks of a tracker measurement before it may reach the filter state.

:meth:`estimation.tracker.TargetTracker.update` never raises on bad data: a NaN/inf
time, position, velocity or covariance, a wrong shape or a non-positive-definite
covariance raises :class:`InvalidMeasurement` here, which the tracker counts as
``invalid``. ``R_p`` is the FOLLOW_TARGET ``position_cov`` (per-axis variances, m^2;
a 3x3 matrix is also accepted), docs/spec/mavlink-notes.md.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["MIN_SIGMA", "InvalidMeasurement", "Measurement", "as_cov3", "as_vec3",
           "checked_measurement"]

MIN_SIGMA = 0.05  # [m], [m/s]: floor of the default measurement sigmas (RTK-grade)

# (t [s], p (3,) [m], v (3,) [m/s] or None, R_p (3, 3) [m^2], R_v (3, 3) or None)
Measurement = tuple[float, np.ndarray, np.ndarray | None, np.ndarray, np.ndarray | None]


class InvalidMeasurement(ValueError):
    """A measurement that must not reach the state (never escapes the tracker)."""


def as_cov3(R: object, what: str) -> np.ndarray:
    """Per-axis variances (3,) or a 3x3 matrix -> a symmetric positive-definite 3x3."""
    R = np.asarray(R, dtype=float)
    diagonal = R.shape == (3,)
    if diagonal:
        R = np.diag(R)
    if R.shape != (3, 3):
        raise InvalidMeasurement(f"{what} must have shape (3,) or (3, 3), not {R.shape}")
    if not np.all(np.isfinite(R)):
        raise InvalidMeasurement(f"non-finite {what}")
    R = 0.5 * (R + R.T)
    # a diagonal matrix's eigenvalues are its diagonal (no eigensolver needed)
    smallest = float(np.min(np.diag(R))) if diagonal else np.linalg.eigvalsh(R)[0]
    if smallest <= 0.0:
        raise InvalidMeasurement(f"{what} is not positive definite")
    return R


def as_vec3(v: object, what: str) -> np.ndarray:
    """A finite 3-vector, or :class:`InvalidMeasurement`."""
    v = np.asarray(v, dtype=float)
    if v.shape != (3,):
        raise InvalidMeasurement(f"{what} must have shape (3,), not {v.shape}")
    if not np.all(np.isfinite(v)):
        raise InvalidMeasurement(f"non-finite {what}")
    return v


def checked_measurement(t_s: float, p_enu: object, v_enu: object | None,
                        R_p: object | None, R_v: object | None,
                        R_p_default: np.ndarray, R_v_default: np.ndarray) -> Measurement:
    """The measurement as the filter takes it, the defaults filled in (``R_v`` only
    with a velocity); raises :class:`InvalidMeasurement`, ``TypeError`` or
    ``ValueError`` on bad data."""
    t = float(t_s)
    if not math.isfinite(t):
        raise InvalidMeasurement(f"non-finite time {t}")
    p = as_vec3(p_enu, "position")
    v = None if v_enu is None else as_vec3(v_enu, "velocity")
    Rp = R_p_default if R_p is None else as_cov3(R_p, "R_p")
    Rv = None
    if v is not None:
        Rv = R_v_default if R_v is None else as_cov3(R_v, "R_v")
    return t, p, v, Rp, Rv
