"""Odometry-style propagation of the target pose and its covariance (paper §5.1, eqs 28-38).

The pose is ``X = [x, y, z, eta, varpi]`` (eq 28): position in the inertial frame I
(ENU, z up, m) and the flight-path angle ``eta`` (up positive) and heading ``varpi``
(from +x toward +y) of the velocity, both inertial (rad). One odometry step observes
the increment ``dZ = [dl, dalpha, dbeta]`` (eq 30: distance travelled, change of
flight-path angle, change of heading) with covariance ``Q`` (3x3). The angles
accumulate first (eq 31), ``eta' = eta + dalpha`` and ``varpi' = varpi + dbeta``, and
the step is taken along the *new* direction ``d(eta', varpi')`` of
``guidance.frames.direction`` (eqs 1-2).

This module follows the corrected math of docs/spec/guidance-math.md §9, which departs from the
paper as printed:

* **Eq 32.** The printed z row is ``dl sin(varpi')``; eq 2 and the ENU frame require
  ``dl sin(eta')``. :func:`increment` uses ``sin(eta')``; :func:`paper_increment` keeps
  the printed row for comparison.
* **Eqs 35-36.** The printed Jacobian drops ``dalpha`` and ``dbeta`` from the trig
  arguments, so its 2nd and 3rd columns are zero in the position rows. :func:`jacobians`
  returns the full ``J`` (5x3) and also ``F = dX_new/dX_old`` (5x5), which the paper
  omits altogether.
* **Eq 37.** The mean is updated with eq 33 and the exact increment, not with the
  linearisation ``X + J dZ``.
* **Eq 38.** ``C + J^T C J`` adds a 3x3 matrix to a 5x5 one and contains no ``Q``: it
  cannot be evaluated. The first-order propagation is
  ``C_new = F C F^T + J Q J^T`` (:func:`propagate`), which assumes that ``dZ`` is
  independent of the prior pose error. :func:`paper_propagate` is the "paper-style"
  baseline that §9 measured (``F = I``, eq 36 ``J``): ``C + J36 Q J36^T``.

Every function broadcasts over leading axes (``X`` is ``(..., 5)``, ``dZ`` ``(..., 3)``,
``C`` ``(..., 5, 5)``, ``Q`` ``(..., 3, 3)``), so a batch of tracks goes through in one
call. Angles are accumulated unwrapped (eq 31); wrap with ``guidance.frames.wrap_pi``
where a principal value is needed.

Glossary: ``C_G`` target pose covariance (5x5, eq 29); ``eta``, ``varpi`` as above;
``dl``, ``dalpha``, ``dbeta`` the odometry increments (eq 30).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "increment",
    "jacobians",
    "paper_increment",
    "paper_jacobian",
    "paper_propagate",
    "propagate",
]


def _as_state(X: np.ndarray, dZ: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    X = np.asarray(X, dtype=float)
    dZ = np.asarray(dZ, dtype=float)
    if X.shape[-1:] != (5,):
        raise ValueError(f"X must have a last axis of length 5, got shape {X.shape}")
    if dZ.shape[-1:] != (3,):
        raise ValueError(f"dZ must have a last axis of length 3, got shape {dZ.shape}")
    return X, dZ


def _new_angle_trig(X: np.ndarray, dZ: np.ndarray):
    """cos/sin of ``eta' = eta + dalpha`` and ``varpi' = varpi + dbeta`` (eq 31)."""
    eta_new = X[..., 3] + dZ[..., 1]
    varpi_new = X[..., 4] + dZ[..., 2]
    return np.cos(eta_new), np.sin(eta_new), np.cos(varpi_new), np.sin(varpi_new)


def increment(X: np.ndarray, dZ: np.ndarray) -> np.ndarray:
    """Pose change ``dX`` of one odometry step, eq 32 corrected (docs/spec/guidance-math.md §9).

    ``dX = [dl c(eta') c(varpi'), dl c(eta') s(varpi'), dl s(eta'), dalpha, dbeta]``,
    i.e. ``dl * d(eta', varpi')`` in position. The paper prints ``dl sin(varpi')`` in the
    z row; that contradicts eq 2 (see :func:`paper_increment`).

    Parameters
    ----------
    X : (..., 5) pose ``[x, y, z, eta, varpi]`` before the step [m, m, m, rad, rad].
    dZ : (..., 3) increment ``[dl, dalpha, dbeta]`` [m, rad, rad].

    Returns
    -------
    dX : (..., 5), so that ``X_new = X + dX`` (eq 33).
    """
    X, dZ = _as_state(X, dZ)
    ce, se, cv, sv = _new_angle_trig(X, dZ)
    dl = dZ[..., 0]
    return np.stack(
        [dl * ce * cv, dl * ce * sv, dl * se, dZ[..., 1], dZ[..., 2]], axis=-1
    )


def jacobians(X: np.ndarray, dZ: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``F = dX_new/dX_old`` (5x5) and ``J = dX_new/d dZ`` (5x3), docs/spec/guidance-math.md §9.

    With ``X_new = X + increment(X, dZ)`` (eqs 32-33 corrected)::

        J = [ c(eta')c(varpi')  -dl s(eta')c(varpi')  -dl c(eta')s(varpi') ]
            [ c(eta')s(varpi')  -dl s(eta')s(varpi')   dl c(eta')c(varpi') ]
            [ s(eta')            dl c(eta')            0                   ]
            [ 0                  1                     0                   ]
            [ 0                  0                     1                   ]

        F = I5 with F[0:3, 3:5] = J[0:3, 1:3]

    ``F`` and ``J`` share their angle columns because ``eta`` and ``dalpha`` (``varpi``
    and ``dbeta``) enter only through their sum. Departs from eq 36, which evaluates
    the trig at the old angles and zeroes the angle columns (:func:`paper_jacobian`),
    and from the paper, which has no ``F``.

    Returns
    -------
    F : (..., 5, 5)
    J : (..., 5, 3)
    """
    X, dZ = _as_state(X, dZ)
    ce, se, cv, sv = _new_angle_trig(X, dZ)
    dl = dZ[..., 0]
    shape = np.broadcast_shapes(X.shape[:-1], dZ.shape[:-1])
    J = np.zeros((*shape, 5, 3))
    J[..., 0, 0] = ce * cv
    J[..., 1, 0] = ce * sv
    J[..., 2, 0] = se
    J[..., 0, 1] = -dl * se * cv
    J[..., 1, 1] = -dl * se * sv
    J[..., 2, 1] = dl * ce
    J[..., 0, 2] = -dl * ce * sv
    J[..., 1, 2] = dl * ce * cv
    # J[..., 2, 2] = 0: the height does not depend on the heading
    J[..., 3, 1] = 1.0
    J[..., 4, 2] = 1.0
    F = np.broadcast_to(np.eye(5), (*shape, 5, 5)).copy()
    F[..., 0:3, 3:5] = J[..., 0:3, 1:3]
    return F, J


def _symmetrise(C: np.ndarray) -> np.ndarray:
    return 0.5 * (C + np.swapaxes(C, -1, -2))


def _check_cov(C: np.ndarray, n: int, name: str) -> np.ndarray:
    C = np.asarray(C, dtype=float)
    if C.shape[-2:] != (n, n):
        raise ValueError(f"{name} must be (..., {n}, {n}), got shape {C.shape}")
    return C


def propagate(
    X: np.ndarray, C: np.ndarray, dZ: np.ndarray, Q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """One odometry step of the pose mean and covariance (eqs 33 and 38, corrected).

    ``X_new = X + increment(X, dZ)`` (eq 33 with the corrected eq 32) and
    ``C_new = F C F^T + J Q J^T`` with ``F, J = jacobians(X, dZ)`` (docs/spec/guidance-math.md §9).
    This is first-order (EKF-style) propagation: it assumes the increment error is
    zero-mean with covariance ``Q`` and independent of the pose error. The result is
    symmetrised to remove round-off asymmetry.

    Parameters
    ----------
    X : (..., 5) pose mean ``[x, y, z, eta, varpi]``.
    C : (..., 5, 5) pose covariance ``C_G`` (eq 29).
    dZ : (..., 3) measured increment ``[dl, dalpha, dbeta]`` (eq 30).
    Q : (..., 3, 3) covariance of ``dZ``.

    Returns
    -------
    X_new : (..., 5)
    C_new : (..., 5, 5)
    """
    X, dZ = _as_state(X, dZ)
    C = _check_cov(C, 5, "C")
    Q = _check_cov(Q, 3, "Q")
    F, J = jacobians(X, dZ)
    # C_new = F C F^T + J Q J^T   (docs/spec/guidance-math.md §9; replaces eq 38)
    C_new = F @ C @ np.swapaxes(F, -1, -2) + J @ Q @ np.swapaxes(J, -1, -2)
    return X + increment(X, dZ), _symmetrise(C_new)


def paper_increment(X: np.ndarray, dZ: np.ndarray) -> np.ndarray:
    """Eq 32 **as printed**, for comparison only: the z row is ``dl sin(varpi')``.

    That row contradicts eq 2 (a climb depends on the flight-path angle, not on the
    heading); use :func:`increment`.
    """
    X, dZ = _as_state(X, dZ)
    ce, _, cv, sv = _new_angle_trig(X, dZ)
    dl = dZ[..., 0]
    return np.stack(
        [dl * ce * cv, dl * ce * sv, dl * sv, dZ[..., 1], dZ[..., 2]], axis=-1
    )


def paper_jacobian(X: np.ndarray) -> np.ndarray:
    """Eq 36 **as printed**: the truncated ``J`` (5x3), for comparison only.

    Evaluated at the *old* angles (eq 35 drops ``dalpha`` and ``dbeta``) with the
    printed ``sin(varpi)`` in the z row and zeros where the position depends on the
    angle increments::

        J36 = [[c(eta)c(varpi), 0, 0], [c(eta)s(varpi), 0, 0], [s(varpi), 0, 0],
               [0, 1, 0], [0, 0, 1]]
    """
    X = np.asarray(X, dtype=float)
    if X.shape[-1:] != (5,):
        raise ValueError(f"X must have a last axis of length 5, got shape {X.shape}")
    ce, cv, sv = np.cos(X[..., 3]), np.cos(X[..., 4]), np.sin(X[..., 4])
    J = np.zeros((*X.shape[:-1], 5, 3))
    J[..., 0, 0] = ce * cv
    J[..., 1, 0] = ce * sv
    J[..., 2, 0] = sv
    J[..., 3, 1] = 1.0
    J[..., 4, 2] = 1.0
    return J


def paper_propagate(
    X: np.ndarray, C: np.ndarray, dZ: np.ndarray, Q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's printed propagation, as the "paper-style" baseline of docs/spec/guidance-math.md
    §9.

    Mean by eq 37, ``X_new = X + J36 dZ`` (:func:`paper_jacobian`). The printed
    covariance update, eq 38 ``C + J^T C J``, cannot be evaluated (``J^T C J`` is 3x3,
    ``C`` is 5x5, and the increment covariance ``Q`` never appears), so this function
    implements the nearest well-formed reading, the one §9 measured: ``F = I`` (no
    transport of the prior angle uncertainty into position) and the truncated eq 36
    ``J``, i.e. ``C_new = C + J36 Q J36^T``. Against Monte Carlo it is off by 14.6 % on
    the §9 case and by 43 % (one step) and 99 % (20 steps) on the case of
    ``tests/estimation/test_pose_covariance.py``, where :func:`propagate` stays within
    sampling noise (< 1 %). Do not use it for estimation.
    """
    X, dZ = _as_state(X, dZ)
    C = _check_cov(C, 5, "C")
    Q = _check_cov(Q, 3, "Q")
    J36 = paper_jacobian(X)
    X_new = X + (J36 @ dZ[..., None])[..., 0]  # eq 37
    C_new = C + J36 @ Q @ np.swapaxes(J36, -1, -2)  # eq 38, read as C + J Q J^T
    return X_new, _symmetrise(C_new)
