"""The tracker's motion models: constant velocity and constant acceleration, F and Q.

Shared by :class:`estimation.tracker.TargetTracker` (one filter per mode) and
:class:`estimation.batch_tracker.BatchIMMTracker` (which takes the Kronecker factors of
the same matrices, :func:`kron_factors`). ENU frame, SI units, time in seconds.

The state is ordered ``x = [p (3), v (3), a (3)]`` (ENU position, velocity,
acceleration), the order of :class:`~estimation.target_estimate.TargetEstimate` ``P``.

``"cv"``  constant velocity, 6 states, white-noise *acceleration* of spectral
    density ``accel_psd`` q_a [m^2/s^3] on each axis (velocity random walk: the
    velocity variance grows by q_a per second)::

        F = [[I, dt I], [0, I]]
        Q = q_a [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]]

``"ca"``  constant acceleration, 9 states, white-noise *jerk* of spectral
    density ``jerk_psd`` q_j [m^2/s^5]::

        F = [[I, dt I, dt^2/2 I], [0, I, dt I], [0, 0, I]]
        Q = q_j [[dt^5/20, dt^4/8, dt^3/6], [dt^4/8, dt^3/3, dt^2/2],
                 [dt^3/6, dt^2/2, dt]] (x) I

``"imm"`` mode 0 = CV and mode 1 = CA. The CV mode is embedded in the 9-state space so
    that the two filters can be mixed: its acceleration is reset to zero at every
    prediction (``F[a, a] = 0``) and given a tiny variance ``CV_ACCEL_HOLD_VAR``.

F and Q are built for the actual interval ``dt`` at every prediction (irregular
measurement times). Q is filterpy's ``Q_continuous_white_noise(..., block_size=3,
order_by_dim=False)`` (the ``[p, v, a]`` ordering), computed with ``np.kron``.
:class:`IntervalCache` keeps the matrices of the few distinct intervals a regular
measurement rate produces.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Generic, TypeVar

import numpy as np

__all__ = [
    "CV_ACCEL_HOLD_VAR",
    "I3",
    "F_ca",
    "F_cv",
    "IntervalCache",
    "Q_ca",
    "Q_cv",
    "Transition",
    "block_diag",
    "kron_factors",
    "measurement_matrix",
    "transitions",
]

CV_ACCEL_HOLD_VAR = 1e-8  # [(m/s^2)^2]: variance of the held-at-zero CV acceleration
I3 = np.eye(3)
I3.setflags(write=False)

Transition = tuple[np.ndarray, np.ndarray]  # (F, Q) of one filter over one interval
_Value = TypeVar("_Value")


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _H(dim_z: int, dim_x: int) -> np.ndarray:
    H = np.zeros((dim_z, dim_x))
    H[:, 0:dim_z] = np.eye(dim_z)
    return _read_only(H)


_HS = {(dz, dx): _H(dz, dx) for dz in (3, 6) for dx in (6, 9)}


def measurement_matrix(dim_z: int, dim_x: int) -> np.ndarray:
    """H of position (``dim_z`` 3) or position and velocity (6) for a ``dim_x`` state
    (6 or 9); a shared read-only array."""
    return _HS[dim_z, dim_x]


def block_diag(*blocks: np.ndarray) -> np.ndarray:
    """``scipy.linalg.block_diag`` of square float blocks, the same values without its
    per-call overhead (~0.25 ms, a sizeable share of one update)."""
    n = sum(b.shape[0] for b in blocks)
    out = np.zeros((n, n))
    i = 0
    for b in blocks:
        k = b.shape[0]
        out[i:i + k, i:i + k] = b
        i += k
    return out


def F_cv(dt: float, dim_x: int = 6) -> np.ndarray:
    """CV transition over ``dt``; with ``dim_x=9`` the acceleration is reset to zero."""
    F = np.eye(dim_x)
    F[0:3, 3:6] = dt * I3
    if dim_x == 9:
        F[6:9, 6:9] = 0.0
    return F


def F_ca(dt: float) -> np.ndarray:
    """CA transition over ``dt`` (9 states)."""
    F = np.eye(9)
    F[0:3, 3:6] = dt * I3
    F[3:6, 6:9] = dt * I3
    F[0:3, 6:9] = 0.5 * dt * dt * I3
    return F


def Q_cv(dt: float, accel_psd: float, dim_x: int = 6) -> np.ndarray:
    """White-noise-acceleration Q over ``dt`` (``accel_psd`` in m^2/s^3).

    Equal to filterpy's ``Q_continuous_white_noise(2, dt, accel_psd, block_size=3,
    order_by_dim=False)`` (tested), written with ``np.kron``: filterpy's reordering
    loop costs ~50 us a call, a sizeable share of one update."""
    # Q = q_a [[dt^3/3, dt^2/2], [dt^2/2, dt]] (x) I_3
    Q1 = np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]]) * accel_psd
    if dim_x == 9:
        Q9 = np.zeros((9, 9))
        Q9[0:6, 0:6] = np.kron(Q1, I3)
        Q9[6:9, 6:9] = CV_ACCEL_HOLD_VAR * I3
        return Q9
    return np.kron(Q1, I3)


def Q_ca(dt: float, jerk_psd: float) -> np.ndarray:
    """White-noise-jerk Q over ``dt`` (``jerk_psd`` in m^2/s^5); equal to filterpy's
    ``Q_continuous_white_noise(3, dt, jerk_psd, block_size=3, order_by_dim=False)``."""
    # Q = q_j [[dt^5/20, dt^4/8, dt^3/6], [dt^4/8, dt^3/3, dt^2/2], [dt^3/6, dt^2/2, dt]] (x) I
    Q1 = np.array([[dt**5 / 20.0, dt**4 / 8.0, dt**3 / 6.0],
                   [dt**4 / 8.0, dt**3 / 3.0, dt**2 / 2.0],
                   [dt**3 / 6.0, dt**2 / 2.0, dt]]) * jerk_psd
    return np.kron(Q1, I3)


def transitions(model: str, dt: float, accel_psd: float, jerk_psd: float,
                ) -> list[Transition]:
    """(F, Q) over ``dt`` of each filter of ``model`` (``"cv"``, ``"ca"``, or ``"imm"``:
    the 9-state CV mode, then CA)."""
    if model == "cv":
        return [(F_cv(dt), Q_cv(dt, accel_psd))]
    if model == "ca":
        return [(F_ca(dt), Q_ca(dt, jerk_psd))]
    return [(F_cv(dt, 9), Q_cv(dt, accel_psd, 9)), (F_ca(dt), Q_ca(dt, jerk_psd))]


def kron_factors(FQ: list[Transition]) -> tuple[np.ndarray, np.ndarray]:
    """(F1, Q1), each (modes, 3, 3), with ``F = kron(F1, I3)`` and ``Q = kron(Q1, I3)``
    for the 9-state transitions ``FQ`` (checked: the batch tracker's layout relies on
    it)."""
    F1 = np.stack([F[::3, ::3] for F, _ in FQ])
    Q1 = np.stack([Q[::3, ::3] for _, Q in FQ])
    for (F, Q), f1, q1 in zip(FQ, F1, Q1, strict=True):
        if not (np.array_equal(F, np.kron(f1, I3)) and np.array_equal(Q, np.kron(q1, I3))):
            raise RuntimeError("F, Q are not kron(., I3)")  # pragma: no cover
    return F1, Q1


class IntervalCache(Generic[_Value]):
    """Values per interval ``dt`` (exact float keys), at most ``size`` of them: a
    regular measurement rate gives a handful of distinct floats (``t - t_prev``
    rounds), an irregular one clears the cache when it is full."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._values: dict[float, _Value] = {}

    def get(self, dt: float, build: Callable[[float], _Value]) -> _Value:
        """The value for ``dt``, built (and kept) on first use; the cached object
        itself (callers that hand it out copy it)."""
        cached = self._values.get(dt)
        if cached is not None:
            return cached
        value = build(dt)
        if len(self._values) >= self.size:
            self._values.clear()
        self._values[dt] = value
        return value
