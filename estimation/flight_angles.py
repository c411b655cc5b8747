"""Flight-path angle and heading of an estimated velocity, with their covariance.

The angles of docs/spec/guidance-math.md §1 (``v = |v| d(mu, varpi)``) that the
guidance law reads from the tracker's velocity estimate
(:meth:`estimation.tracker.TargetTracker.flight_angles`).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["MU_VAR_CAP", "VARPI_VAR_CAP", "velocity_angles"]

# Variances of a uniformly distributed angle: what "nothing known" means for the
# flight-path angle mu in [-pi/2, pi/2] and the heading varpi in (-pi, pi].
MU_VAR_CAP = math.pi**2 / 12.0
VARPI_VAR_CAP = math.pi**2 / 3.0


def velocity_angles(v: np.ndarray, Pvv: np.ndarray) -> tuple[float, float, np.ndarray]:
    """Flight-path angle ``mu`` and heading ``varpi`` [rad] of the velocity ``v`` [m/s]
    and their 2x2 covariance ``C_angles`` by first-order propagation of its 3x3
    covariance ``Pvv``::

        h = hypot(v_x, v_y), s^2 = |v|^2
        d mu / d v    = [-v_x v_z / (s^2 h), -v_y v_z / (s^2 h), h / s^2]
        d varpi / d v = [-v_y / h^2, v_x / h^2, 0]
        C_angles = J P_vv J^T

    Where the linearisation breaks down (|v| or h near 0 against its uncertainty)
    each variance is capped at that of a uniform angle (``MU_VAR_CAP`` = pi^2/12,
    ``VARPI_VAR_CAP`` = pi^2/3), keeping the correlation; never NaN."""
    vx, vy, vz = (float(c) for c in v)
    h = math.hypot(vx, vy)
    s2 = h * h + vz * vz
    mu = math.atan2(vz, h)
    varpi = math.atan2(vy, vx)
    h_safe = max(h, 1e-12)
    s2_safe = max(s2, 1e-24)
    J = np.array([[-vx * vz / (s2_safe * h_safe), -vy * vz / (s2_safe * h_safe),
                   h / s2_safe],
                  [-vy / h_safe**2, vx / h_safe**2, 0.0]])
    with np.errstate(all="ignore"):
        C = J @ Pvv @ J.T
    caps = (MU_VAR_CAP, VARPI_VAR_CAP)
    var = [C[k, k] if math.isfinite(C[k, k]) and C[k, k] <= caps[k] else caps[k]
           for k in range(2)]
    if h == 0.0:
        var[1] = caps[1]
    if s2 == 0.0:
        var[0] = caps[0]
    denom = math.sqrt(C[0, 0] * C[1, 1]) if np.all(np.isfinite(C)) else 0.0
    rho = float(np.clip(C[0, 1] / denom, -1.0, 1.0)) if denom > 0.0 else 0.0
    c01 = rho * math.sqrt(var[0] * var[1])
    return mu, varpi, np.array([[var[0], c01], [c01, var[1]]])
