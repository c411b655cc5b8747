"""Uncertainty of the LOS angles from position uncertainty (paper §5.2, eqs 39-48).

With ``d = p_G - p_V`` (target minus vehicle, inertial ENU, m), ``h = hypot(d_x, d_y)``
and ``rho^2 = h^2 + d_z^2``, the LOS pitch and yaw are (docs/spec/guidance-math.md §1)::

    xi_L       = atan2(d_z, h)        (eq 39)
    vartheta_L = atan2(d_y, d_x)      (eq 44, corrected)

and to first order their joint covariance is ``C_LOS = G C6 G^T`` with ``C6`` the 6x6
covariance of ``[p_G; p_V]`` and (docs/spec/guidance-math.md §9)::

    grad_d xi       = [-d_x d_z/(rho^2 h), -d_y d_z/(rho^2 h), h/rho^2]
    grad_d vartheta = [-d_y/h^2, d_x/h^2, 0]
    G (2x6)         = [[grad_d xi, -grad_d xi], [grad_d vartheta, -grad_d vartheta]]

Where this departs from the paper:

* **Angles, not tangents.** Eqs 40 and 45 propagate ``g1 = tan xi_L`` and
  ``g2 = tan vartheta_L``; their variances are not angle variances, and ``tan`` is
  singular at +-90 deg. The tangent forms are kept (:func:`f1`, :func:`f2` and their
  gradients) and relate to the angle gradients by ``grad xi = grad f1 / (1 + f1^2)``.
* **Eq 44.** The printed ``tan vartheta_L = (y_G - y_V)/(z_G - z_V)`` uses the height
  difference; the yaw is ``atan2(d_y, d_x)``, so :func:`f2` is ``d_y/d_x`` with
  gradient ``[-d_y/d_x^2, 1/d_x, 0]`` (x, y only). :func:`paper_f2` keeps the printed
  ``d_y/d_z`` for comparison (Example 5: 40.96 deg instead of 48.16 deg).
* **Eqs 42 and 47 joint.** The paper computes two separate scalar variances, each from
  its own sub-covariance (eqs 41, 46). Both angles depend on the same ``d``, so they are
  correlated (correlation ~0.63 in the §9 test): :func:`los_covariance` returns the full
  2x2 ``C_LOS``. ``C6`` must include the target-vehicle cross-covariance
  ``C_GV = Cov(p_G, p_V)``: it enters as ``Cov(d) = C_G + C_V - C_GV - C_GV^T``, and
  leaving it out (a common error when the two positions come from one sensor) is
  off by ~12 % in §9.

Near-vertical LOS (``h -> 0``). ``|grad vartheta| = 1/h`` diverges and the yaw is
undefined at ``h = 0``; the linearisation is only meaningful while the position error
is small against ``h``. :func:`los_covariance` therefore

1. treats ``h <= H_MIN_REL * rho`` (``H_MIN_REL = 1e-6``, i.e. the LOS within 1e-6 rad
   of the vertical; this includes ``rho = 0``) as vertical: the yaw is reported as
   uninformative, variance ``VAR_VARTHETA_MAX = pi^2/3`` (uniform on the circle),
   uncorrelated with the pitch; the pitch variance is ``trace(Cov(d)_xy)/rho^2``, the
   first-order mean-square deviation from +-90 deg, which bounds every directional
   linearisation (``VAR_XI_MAX`` if ``rho = 0``);
2. caps the variances elsewhere at the variance of an angle uniform over its range,
   ``VAR_VARTHETA_MAX = pi^2/3`` for the yaw and ``VAR_XI_MAX = pi^2/12`` for the pitch
   (on [-pi/2, pi/2]), by scaling the row and column of the capped angle, which keeps
   ``C_LOS`` positive semi-definite and keeps the correlation coefficient.

So it never returns NaN or inf for finite input. The raw gradient functions
(:func:`grad_xi`, :func:`grad_vartheta`, :func:`G`) are the formulas above; they are
undefined (NaN) at ``h = 0``.

All functions broadcast over leading axes (points ``(..., 3)``, ``C6`` ``(..., 6, 6)``).
Glossary: ``xi_L`` LOS pitch, ``vartheta_L`` LOS yaw (``guidance/GLOSSARY.md``).
"""

from __future__ import annotations

import math

import numpy as np

from guidance.frames import los_angles

__all__ = [
    "H_MIN_REL",
    "VAR_VARTHETA_MAX",
    "VAR_XI_MAX",
    "G",
    "f1",
    "f2",
    "grad_f1",
    "grad_f2",
    "grad_vartheta",
    "grad_xi",
    "joint_covariance",
    "los_angles_with_covariance",
    "los_covariance",
    "los_covariance_from_parts",
    "paper_f2",
    "paper_grad_f2",
]

#: ``h <= H_MIN_REL * rho`` counts as a vertical LOS (angle to the vertical <= 1e-6 rad).
H_MIN_REL = 1e-6
#: Variance of the yaw when it carries no information: uniform on (-pi, pi].
VAR_VARTHETA_MAX = math.pi**2 / 3.0
#: Variance of the pitch when it carries no information: uniform on [-pi/2, pi/2].
VAR_XI_MAX = math.pi**2 / 12.0


def _vec3(d: np.ndarray) -> np.ndarray:
    d = np.asarray(d, dtype=float)
    if d.shape[-1:] != (3,):
        raise ValueError(f"expected a last axis of length 3, got shape {d.shape}")
    return d


def grad_xi(d: np.ndarray) -> np.ndarray:
    """``grad_d xi_L = [-d_x d_z/(rho^2 h), -d_y d_z/(rho^2 h), h/rho^2]`` (§9, eqs 39, 43).

    Gradient of the pitch ``xi_L = atan2(d_z, h)`` with respect to ``d = p_G - p_V``
    [1/m]; with respect to ``p_V`` it is the negative. NaN at ``h = 0``.
    """
    d = _vec3(d)
    h = np.hypot(d[..., 0], d[..., 1])
    rho2 = h * h + d[..., 2] ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        k = -d[..., 2] / (rho2 * h)
        return np.stack([k * d[..., 0], k * d[..., 1], h / rho2], axis=-1)


def grad_vartheta(d: np.ndarray) -> np.ndarray:
    """``grad_d vartheta_L = [-d_y/h^2, d_x/h^2, 0]`` (§9; corrected eq 48).

    Gradient of the yaw ``vartheta_L = atan2(d_y, d_x)`` with respect to ``d`` [1/m];
    its norm is ``1/h``, which diverges as the LOS approaches the vertical. NaN at
    ``h = 0``.
    """
    d = _vec3(d)
    h2 = d[..., 0] ** 2 + d[..., 1] ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.stack([-d[..., 1] / h2, d[..., 0] / h2, np.zeros_like(h2)], axis=-1)


def G(d: np.ndarray) -> np.ndarray:
    """The 2x6 Jacobian of ``(xi_L, vartheta_L)`` over ``[p_G; p_V]`` (§9).

    ``G = [[grad xi, -grad xi], [grad vartheta, -grad vartheta]]``: row 0 the pitch,
    row 1 the yaw; columns 0-2 ``p_G``, columns 3-5 ``p_V``. Shape ``(..., 2, 6)``.
    """
    g = np.stack([grad_xi(d), grad_vartheta(d)], axis=-2)
    return np.concatenate([g, -g], axis=-1)


def joint_covariance(
    C_G: np.ndarray, C_V: np.ndarray, C_GV: np.ndarray | None = None
) -> np.ndarray:
    """Assemble ``C6 = [[C_G, C_GV], [C_GV^T, C_V]]``, the covariance of ``[p_G; p_V]``.

    ``C_G`` may be the 3x3 target position covariance or the 5x5 pose covariance of
    :mod:`estimation.pose_covariance` (eq 29), whose position block is used. ``C_GV`` is
    ``Cov(p_G, p_V) = E[(p_G - E p_G)(p_V - E p_V)^T]`` (3x3); ``None`` means zero, which
    is only right when the two estimates share no sensor, bias or frame error.
    """
    C_G = np.asarray(C_G, dtype=float)
    C_V = np.asarray(C_V, dtype=float)
    if C_G.shape[-2:] == (5, 5):
        C_G = C_G[..., 0:3, 0:3]
    if C_G.shape[-2:] != (3, 3) or C_V.shape[-2:] != (3, 3):
        raise ValueError(f"C_G and C_V must be 3x3 (C_G may be 5x5), got {C_G.shape}, "
                         f"{C_V.shape}")
    if C_GV is None:
        C_GV = np.zeros(np.broadcast_shapes(C_G.shape, C_V.shape))
    C_GV = np.asarray(C_GV, dtype=float)
    if C_GV.shape[-2:] != (3, 3):
        raise ValueError(f"C_GV must be 3x3, got {C_GV.shape}")
    shape = np.broadcast_shapes(C_G.shape[:-2], C_V.shape[:-2], C_GV.shape[:-2])
    C6 = np.zeros((*shape, 6, 6))
    C6[..., 0:3, 0:3] = C_G
    C6[..., 3:6, 3:6] = C_V
    C6[..., 0:3, 3:6] = C_GV
    C6[..., 3:6, 0:3] = np.swapaxes(C_GV, -1, -2)
    return C6


def los_covariance(p_G: np.ndarray, p_V: np.ndarray, C6: np.ndarray) -> np.ndarray:
    """First-order 2x2 covariance of ``(xi_L, vartheta_L)``: ``C_LOS = G C6 G^T`` (§9).

    Replaces the separate scalar variances of eqs 42 and 47 by the joint covariance
    (index 0 the pitch, 1 the yaw; rad^2). ``C6`` is the 6x6 covariance of
    ``[p_G; p_V]`` including the cross-covariance (see :func:`joint_covariance`). A
    near-vertical LOS and variances beyond the uninformative values are handled as the
    module docstring describes; the result is finite and symmetric for finite input.
    """
    p_G = _vec3(p_G)
    p_V = _vec3(p_V)
    C6 = np.asarray(C6, dtype=float)
    if C6.shape[-2:] != (6, 6):
        raise ValueError(f"C6 must be (..., 6, 6), got shape {C6.shape}")
    d = p_G - p_V
    h = np.hypot(d[..., 0], d[..., 1])
    rho2 = h * h + d[..., 2] ** 2
    rho = np.sqrt(rho2)
    regular = h > H_MIN_REL * rho  # False for rho == 0 as well

    # Regular LOS: C_LOS = G C6 G^T, with the gradients evaluated on a safe d
    d_safe = np.where(regular[..., None], d, np.array([1.0, 0.0, 0.0]))
    Gm = G(d_safe)
    C_reg = Gm @ C6 @ np.swapaxes(Gm, -1, -2)

    # Vertical LOS: yaw uninformative and uncorrelated, pitch from the horizontal spread
    Cd = (C6[..., 0:3, 0:3] + C6[..., 3:6, 3:6]
          - C6[..., 0:3, 3:6] - C6[..., 3:6, 0:3])  # Cov(d)
    trace_xy = Cd[..., 0, 0] + Cd[..., 1, 1]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        var_xi_vert = np.where(rho2 > 0.0, trace_xy / np.where(rho2 > 0.0, rho2, 1.0),
                               VAR_XI_MAX)
    C_vert = np.zeros_like(C_reg)
    C_vert[..., 0, 0] = np.minimum(var_xi_vert, VAR_XI_MAX)
    C_vert[..., 1, 1] = VAR_VARTHETA_MAX

    C = np.where(regular[..., None, None], C_reg, C_vert)
    C = 0.5 * (C + np.swapaxes(C, -1, -2))

    # Cap at the uninformative variances by scaling rows/columns (keeps PSD, correlation)
    caps = np.array([VAR_XI_MAX, VAR_VARTHETA_MAX])
    var = np.diagonal(C, axis1=-2, axis2=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(var > caps, np.sqrt(caps / np.where(var > caps, var, 1.0)), 1.0)
    return C * s[..., :, None] * s[..., None, :]


def los_covariance_from_parts(
    p_G: np.ndarray,
    p_V: np.ndarray,
    C_G: np.ndarray,
    C_V: np.ndarray,
    C_GV: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`los_covariance` from the blocks: ``C_G`` (3x3 or 5x5 pose), ``C_V`` (3x3)
    and the optional cross-covariance ``C_GV = Cov(p_G, p_V)`` (3x3, default zero)."""
    return los_covariance(p_G, p_V, joint_covariance(C_G, C_V, C_GV))


def los_angles_with_covariance(
    p_G: np.ndarray, p_V: np.ndarray, C6: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(xi_L, vartheta_L, C_LOS)``: the LOS angles (§1, via ``guidance.frames``) and
    their 2x2 covariance (:func:`los_covariance`). At ``h = 0`` the yaw is reported as
    0 (``atan2(0, 0)``) with the uninformative variance ``VAR_VARTHETA_MAX``."""
    d = _vec3(p_G) - _vec3(p_V)
    xi_L, vartheta_L = los_angles(d)
    return xi_L, vartheta_L, los_covariance(p_G, p_V, C6)


# --- tangent forms of eqs 39-48 ------------------------------------------------------


def f1(d: np.ndarray) -> np.ndarray:
    """``f1 = tan xi_L = d_z / h`` (eqs 39-40). Singular (inf) on a vertical LOS."""
    d = _vec3(d)
    return d[..., 2] / np.hypot(d[..., 0], d[..., 1])


def grad_f1(d: np.ndarray) -> np.ndarray:
    """``grad_d f1 = [-d_x d_z/h^3, -d_y d_z/h^3, 1/h]`` (eq 43 over ``d``; §9).

    Over ``[p_G; p_V]`` the gradient is ``[grad_d f1, -grad_d f1]``. Relates to the
    pitch by ``grad xi = grad f1 / (1 + f1^2)``.
    """
    d = _vec3(d)
    h = np.hypot(d[..., 0], d[..., 1])
    k = -d[..., 2] / h**3
    return np.stack([k * d[..., 0], k * d[..., 1], 1.0 / h], axis=-1)


def f2(d: np.ndarray) -> np.ndarray:
    """``f2 = tan vartheta_L = d_y / d_x``: eq 44 **corrected** (docs/spec/guidance-math.md §9,
    §10).

    ``atan(f2)`` is the yaw only for ``d_x > 0``; the quadrant is lost and ``d_x = 0``
    is singular, which is why :func:`grad_vartheta` uses ``atan2``.
    """
    d = _vec3(d)
    return d[..., 1] / d[..., 0]


def grad_f2(d: np.ndarray) -> np.ndarray:
    """``grad_d f2 = [-d_y/d_x^2, 1/d_x, 0]`` (corrected eq 48; x and y only)."""
    d = _vec3(d)
    return np.stack([-d[..., 1] / d[..., 0] ** 2, 1.0 / d[..., 0], np.zeros_like(d[..., 0])],
                    axis=-1)


def paper_f2(d: np.ndarray) -> np.ndarray:
    """Eq 44 **as printed**, ``(y_G - y_V)/(z_G - z_V) = d_y / d_z``, for comparison only.

    This is not the tangent of the yaw (docs/spec/guidance-math.md §10: Example 5 gives 40.96 deg
    instead of 48.16 deg); use :func:`f2`.
    """
    d = _vec3(d)
    return d[..., 1] / d[..., 2]


def paper_grad_f2(d: np.ndarray) -> np.ndarray:
    """Gradient of :func:`paper_f2` over ``d`` (eq 48 as printed: y and z only)."""
    d = _vec3(d)
    return np.stack([np.zeros_like(d[..., 0]), 1.0 / d[..., 2], -d[..., 1] / d[..., 2] ** 2],
                    axis=-1)
