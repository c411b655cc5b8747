"""The target estimate handed to guidance, and the estimator for perfect measurements.

Guidance never differences raw positions (docs/spec/guidance-math.md §12): it reads a
:class:`TargetEstimate`. With the mission's default ``measurement`` (perfect: every
step, no noise) the simulator measures the target's true position and the velocity
it holds over the step; :class:`PerfectMeasurementEstimator` passes them through and
derives the acceleration the APN baseline needs by low-pass filtering velocity
differences (time constant ``tau_s``), since raw finite differences of a dithering
target diverge (§7). Noisy, sparse measurements go through the filterpy tracker
instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class TargetEstimate:
    """ENU, SI. ``P`` is the 9x9 covariance of [p, v, a] where known, else None."""

    t_s: float
    p_m: np.ndarray
    v_m_s: np.ndarray
    a_m_s2: np.ndarray
    P: np.ndarray | None = None


@dataclass
class PerfectMeasurementEstimator:
    tau_s: float = 1.0
    _last_t: float | None = field(default=None, init=False)
    _last_v: np.ndarray | None = field(default=None, init=False)
    _a: np.ndarray = field(default_factory=lambda: np.zeros(3), init=False)

    def update(self, t_s: float, p_m: np.ndarray, v_m_s: np.ndarray) -> TargetEstimate:
        v = np.asarray(v_m_s, dtype=float)
        if self._last_t is not None and t_s > self._last_t:
            dt = t_s - self._last_t
            a_raw = (v - self._last_v) / dt
            alpha = 1.0 - math.exp(-dt / self.tau_s)
            self._a = self._a + alpha * (a_raw - self._a)
        self._last_t, self._last_v = t_s, v
        return TargetEstimate(t_s, np.asarray(p_m, dtype=float), v, self._a.copy())


def predict(estimate: TargetEstimate, t_s: float) -> TargetEstimate:
    """Constant-acceleration extrapolation of ``estimate`` to time ``t_s``."""
    dt = t_s - estimate.t_s
    if dt == 0.0:
        return estimate
    p = estimate.p_m + dt * estimate.v_m_s + 0.5 * dt * dt * estimate.a_m_s2
    v = estimate.v_m_s + dt * estimate.a_m_s2
    return TargetEstimate(t_s, p, v, estimate.a_m_s2, estimate.P)


class PerfectMeasurementBatch:
    """:class:`PerfectMeasurementEstimator` for ``n`` runs in lockstep (the campaigns'
    lockstep engine): the same arithmetic row by row (tested), one measurement time for
    the rows ``active``. ``estimate(t)`` is :func:`predict` of each row's last update."""

    def __init__(self, n: int, tau_s: float = 1.0) -> None:
        self.tau_s = tau_s
        self.t_s = np.full(n, np.nan)  # time of each row's last update
        self.p_m = np.zeros((n, 3))
        self.v_m_s = np.zeros((n, 3))
        self.a_m_s2 = np.zeros((n, 3))
        self.seen = np.zeros(n, dtype=bool)

    def update(self, t_s: float, p_m: np.ndarray, v_m_s: np.ndarray,
               active: np.ndarray) -> None:
        rows = np.flatnonzero(active)
        later = rows[self.seen[rows] & (t_s > self.t_s[rows])]
        if later.size:
            dt = t_s - self.t_s[later]
            a_raw = (v_m_s[later] - self.v_m_s[later]) / dt[:, None]
            alpha = 1.0 - np.exp(-dt / self.tau_s)
            a = self.a_m_s2[later]
            self.a_m_s2[later] = a + alpha[:, None] * (a_raw - a)
        self.t_s[rows] = t_s
        self.p_m[rows] = p_m[rows]
        self.v_m_s[rows] = v_m_s[rows]
        self.seen[rows] = True

    def estimate(self, t_s: float, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                              np.ndarray]:
        """(p, v, a) of ``rows`` extrapolated to ``t_s`` (constant acceleration)."""
        dt = (t_s - self.t_s[rows])[:, None]
        p, v, a = self.p_m[rows], self.v_m_s[rows], self.a_m_s2[rows]
        moved = dt != 0.0
        return (np.where(moved, p + dt * v + 0.5 * dt * dt * a, p),
                np.where(moved, v + dt * a, v), a.copy())
