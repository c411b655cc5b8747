"""Parallel navigation (keep the LOS direction constant), docs/spec/guidance-math.md §3-§5.

Three layers, each tested against the others:

* :func:`parallel_velocity` - the recommended vector form (§3.1).
* :func:`table1_velocity` - the four cases of the paper's Table 1 (eqs 14-17, also
  21-22), evaluated literally in LOS-frame angles (§3.2). They are one law: every
  case gives the vector form's velocity (tests check this on random geometries).
* :func:`los_shaping` - the perpendicular term that turns the LOS toward commanded
  approach angles ``los_pitch`` / ``los_yaw`` (§5), expressed as a change of the target
  velocity that the law copies, so it composes with either form.

Departures from the paper (all from ``docs/spec/guidance-math.md``):
eq 4 / 7 use LOS-frame angles (eta, sigma), not inertial (mu, varpi); ``M_IL`` comes
from the measured LOS every step (eq 20 leaves it unspecified; fixed angles miss by
84.5 m); speeds in cases 3-4 are negative only in the algebra, the physical velocity
is the same as case 1 (Table 1 is one law); the infeasible case ``|g_perp| > v_V``
(arcsin argument > 1), which the paper excludes by Assumption 1, falls back to pure
pursuit and is flagged.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from guidance.frames import M_IL, angles, cross, direction, dot, los_angles, norm, unit
from guidance.law import Engagement, LawCommand

K_L_DEFAULT = 0.5  # LOS-shaping gain, 1/s (§5)
T_GO_MAX_S = 20.0  # predictive option: horizon cap on the time-to-go, s
SHAPING_RESERVE = 0.15  # fraction of v_V kept for closing while shaping (§5)


def _perp(v: np.ndarray, e: np.ndarray) -> np.ndarray:
    return v - dot(v, e)[..., None] * e


def parallel_velocity(e: np.ndarray, v_G: np.ndarray, v_V: float | np.ndarray,
                      ) -> tuple[np.ndarray, bool | np.ndarray]:
    """§3.1: ``v_cmd = g_perp + sqrt(v_V^2 - |g_perp|^2) e`` with ``g_perp`` the target
    velocity perpendicular to the unit LOS ``e``.

    The relative velocity is then parallel to ``e``: both LOS rates vanish (eq 6) and
    ``rho_dot = v_G.e - sqrt(v_V^2 - |g_perp|^2) <= -(v_V - v_G)`` (Theorem 3.1 as
    corrected). Returns ``(v_cmd, feasible)``; when ``|g_perp| > v_V`` no collision
    course exists and the fallback is pure pursuit ``v_V e``. With a leading batch axis
    (``e`` of shape (B, 3), ``v_V`` a float or (B,)) ``feasible`` is a (B,) array.
    """
    g_perp = _perp(v_G, e)
    radial2 = v_V**2 - dot(g_perp, g_perp)
    if np.ndim(radial2) == 0:
        if radial2 < 0.0:
            return v_V * e, False
        return g_perp + np.sqrt(radial2) * e, True
    ok = radial2 >= 0.0
    speed = np.asarray(v_V, dtype=float)[..., None]
    v = np.where(ok[..., None], g_perp + np.sqrt(np.maximum(radial2, 0.0))[..., None] * e,
                 speed * e)
    return v, ok


def _table1_speed(case: int, v_V_signed: float) -> tuple[float, float]:
    """(|v_V|, v_V with the sign of Table 1's ``case``); ValueError for another case."""
    if case not in (1, 2, 3, 4):
        raise ValueError(f"Table 1 has cases 1-4, not {case!r}")
    speed = abs(v_V_signed)
    return speed, speed if case in (1, 2) else -speed


def _table1_angles(case: int, jiao1, jiao2) -> tuple:
    """``(eta_V, sigma_V)`` of Table 1's ``case`` (eqs 14-17) from eqs 21-22's angles
    (floats or arrays)."""
    return {
        1: (jiao1, jiao2),
        2: (np.pi - jiao1, np.pi + jiao2),
        3: (jiao1, np.pi - jiao2),
        4: (np.pi - jiao1, -jiao2),
    }[case]


def table1_velocity(
    case: int, e: np.ndarray, v_G: np.ndarray, v_V_signed: float
) -> tuple[np.ndarray, bool]:
    """Eqs 14-17 literally, with the target's velocity angles in the LOS frame (§3.2).

    ``M = M_IL`` from the measured LOS ``e``; ``(eta_G, sigma_G) = angles(M v_G)``;
    ``jiao1 = arcsin(v_G/v_V sin eta_G)``,
    ``jiao2 = arcsin(v_G cos eta_G sin sigma_G / (v_V cos jiao1))`` (eqs 21-22), and

    ============  ==========  ===============  ================
    case          sign v_V    eta_V            sigma_V
    ============  ==========  ===============  ================
    1 (eq 14)     > 0         jiao1            jiao2
    2 (eq 15)     > 0         pi - jiao1       pi + jiao2
    3 (eq 16)     < 0         jiao1            pi - jiao2
    4 (eq 17)     < 0         pi - jiao1       -jiao2
    ============  ==========  ===============  ================

    ``v^L = v_V d(eta_V, sigma_V)`` and ``v^I = M^T v^L`` (eq 18). The sign of
    ``v_V_signed`` is forced to the case's sign; its magnitude is the speed.
    Returns ``(v_cmd, feasible)``; an arcsin argument outside [-1, 1] is infeasible
    and falls back to pure pursuit.
    """
    speed, v_V = _table1_speed(case, v_V_signed)
    xi_L, vartheta_L = los_angles(e)
    M = M_IL(xi_L, vartheta_L)
    v_G_L = M @ v_G
    v_G_abs = float(norm(v_G))
    eta_G, sigma_G = angles(v_G_L)
    arg1 = v_G_abs / v_V * np.sin(eta_G)
    if abs(arg1) > 1.0 or speed == 0.0:
        return speed * e, False
    jiao1 = np.arcsin(arg1)
    arg2 = v_G_abs * np.cos(eta_G) * np.sin(sigma_G) / (v_V * np.cos(jiao1))
    if abs(arg2) > 1.0 + 1e-12:
        return speed * e, False
    jiao2 = np.arcsin(np.clip(arg2, -1.0, 1.0))
    eta_V, sigma_V = _table1_angles(case, jiao1, jiao2)
    v_L = v_V * direction(eta_V, sigma_V)
    return M.T @ v_L, True


def table1_velocity_batch(case: int, e: np.ndarray, v_G: np.ndarray, v_V_signed: float,
                          ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`table1_velocity` over a leading batch axis (``e``, ``v_G`` of shape (B, 3),
    one ``case`` and speed): ``(v_cmd (B, 3), feasible (B,))``, the same numbers row by
    row to round-off (tested). A twin rather than one shape-generic function: the
    one-engagement form is a per-step hot path written with Python floats. The
    rotations are written as sums over the three components, not batched matmuls, so
    a row's numbers do not depend on the batch it is in."""
    speed, v_V = _table1_speed(case, float(v_V_signed))
    xi_L, vartheta_L = los_angles(e)
    M = M_IL(xi_L, vartheta_L)  # (B, 3, 3)
    v_G_L = np.sum(M * v_G[:, None, :], axis=-1)
    eta_G, sigma_G = angles(v_G_L)
    with np.errstate(all="ignore"):
        arg1 = norm(v_G) / v_V * np.sin(eta_G)
        jiao1 = np.arcsin(np.clip(arg1, -1.0, 1.0))
        arg2 = norm(v_G) * np.cos(eta_G) * np.sin(sigma_G) / (v_V * np.cos(jiao1))
        jiao2 = np.arcsin(np.clip(arg2, -1.0, 1.0))
    ok = (np.abs(arg1) <= 1.0) & (speed != 0.0) & (np.abs(arg2) <= 1.0 + 1e-12)
    eta_V, sigma_V = _table1_angles(case, jiao1, jiao2)
    v_L = v_V * direction(eta_V, sigma_V)
    v_I = np.sum(M * v_L[:, :, None], axis=-2)  # M^T v_L
    return np.where(ok[:, None], v_I, speed * e), ok


def los_shaping(
    e: np.ndarray,
    rho: float | np.ndarray,
    v_G: np.ndarray,
    v_V: float | np.ndarray,
    e_c: np.ndarray,
    Ts: float,
    k_L: float = K_L_DEFAULT,
) -> np.ndarray:
    """§5: the perpendicular velocity ``s u`` that rotates the LOS toward ``e_c``.

    ``phi = angle(e, e_c)``, ``t_hat = unit(e_c - (e.e_c) e)``,
    ``u = -rho omega t_hat`` with ``omega = min(k_L phi, phi / Ts)``, and ``s`` the
    largest value in [0, 1] with
    ``|g_perp + s u|^2 <= v_V^2 - (max(v_G.e, 0) + 0.15 v_V)^2``, so that shaping never
    takes the closing speed below 15 % of v_V. The law then treats ``v_G + s u`` as the
    target velocity (the vehicle adds ``s u`` to what it copies), which makes the
    relative velocity ``-s u``: the LOS turns toward ``e_c`` at rate ``s omega``.
    ``phi = 0`` gives zero, i.e. plain parallel navigation. Broadcasts over a leading
    batch axis (one engagement is the batch of shape ``()``).
    """
    with np.errstate(all="ignore"):
        cos_phi = np.clip(dot(e, e_c), -1.0, 1.0)
        phi = np.arccos(cos_phi)
        t_raw = e_c - cos_phi[..., None] * e
        # e_c opposite e: any perpendicular direction will do
        alt = cross(e, np.broadcast_to([0.0, 0.0, 1.0], np.shape(e)))
        alt = np.where((norm(alt) < 1e-12)[..., None],
                       cross(e, np.broadcast_to([1.0, 0.0, 0.0], np.shape(e))), alt)
        t_raw = np.where((norm(t_raw) < 1e-12)[..., None], alt, t_raw)
        t_hat = unit(t_raw)
        omega = np.minimum(k_L * phi, phi / Ts)
        u = -(np.asarray(rho) * omega)[..., None] * t_hat
        g_perp = _perp(v_G, e)
        budget = v_V**2 - (np.maximum(dot(v_G, e), 0.0) + SHAPING_RESERVE * v_V) ** 2
        c = dot(g_perp, g_perp) - budget
        a = dot(u, u)
        b = 2.0 * dot(g_perp, u)
        # largest root of a s^2 + b s + c = 0 (c <= 0, so real and >= 0)
        s = (-b + np.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)
        none = (phi < 1e-12) | (np.asarray(rho) <= 0.0) | (budget <= 0.0) | (c > 0.0)
        s = np.where(none, 0.0, np.clip(s, 0.0, 1.0))
        return np.where(none[..., None], 0.0, s[..., None] * u)


def predicted_target_velocity(e: np.ndarray, rho: float | np.ndarray, v_G: np.ndarray,
                              a_G: np.ndarray, v_V: float | np.ndarray) -> np.ndarray:
    """The predictive option (our addition, not in the paper).

    Plain parallel navigation assumes the target keeps its current velocity. With an
    estimated acceleration ``a_G`` held over the time-to-go ``t_go``, the target's mean
    velocity until intercept is ``v_G + a_G t_go / 2`` (its displacement is
    ``v_G t + a_G t^2 / 2``); flying parallel navigation on that velocity aims at where
    the target will be. ``t_go = rho / closing speed`` from the plain solution, refined
    once with the predicted one and capped at ``T_GO_MAX_S``; when no collision course
    exists the current velocity is used. Broadcasts over a leading batch axis.
    """
    v_pn, ok = parallel_velocity(e, v_G, v_V)
    plain = np.logical_not(ok)  # rows that keep the current velocity
    v_eff = v_G
    with np.errstate(all="ignore"):
        for _ in range(2):
            closing = dot(v_pn - v_eff, e)
            plain = plain | (closing <= 1e-6)
            t_go = np.minimum(rho / closing, T_GO_MAX_S)
            v_eff = v_G + (0.5 * t_go)[..., None] * a_G
            v_pn, ok = parallel_velocity(e, v_eff, v_V)
            plain = plain | np.logical_not(ok)
    return np.where(np.asarray(plain)[..., None], v_G, v_eff)


AngleFn = Callable[[float, float], float | np.ndarray]  # (k, t) -> angle [rad]


@dataclass(frozen=True)
class ParallelNavigation:
    """The parallel-navigation law with optional commanded approach angles.

    ``case`` None evaluates the vector form (mission ``case: auto``); 1-4 the literal
    Table 1 branch. ``los_pitch`` / ``los_yaw`` are functions of ``(k, t)`` (compiled
    mission expressions) giving the commanded LOS ``xi_L`` / ``vartheta_L``; where one is
    missing, the current LOS angle is used for it.
    """

    case: int | None = None
    los_pitch: AngleFn | None = None
    los_yaw: AngleFn | None = None
    k_L: float = K_L_DEFAULT
    negative_speed: bool = False  # the mission wrote v_V < 0 (cases 3-4)
    predictive: bool = False  # aim with the estimated acceleration over the time-to-go
    name: str = "parallel"

    def command(self, eng: Engagement) -> LawCommand:
        r = eng.p_G - eng.p_V
        rho = float(norm(r))
        if rho == 0.0:
            return LawCommand(np.zeros(3), True, "at_target")
        e = r / rho
        v_G = np.asarray(eng.v_G, dtype=float)
        if self.predictive:
            v_G = predicted_target_velocity(e, rho, v_G, np.asarray(eng.a_G, dtype=float),
                                            eng.speed_m_s)
        shaped = False
        if self.los_pitch is not None or self.los_yaw is not None:
            xi_now, th_now = los_angles(e)
            xi_c = float(self.los_pitch(eng.k, eng.t_s)) if self.los_pitch else float(xi_now)
            th_c = float(self.los_yaw(eng.k, eng.t_s)) if self.los_yaw else float(th_now)
            su = los_shaping(e, rho, v_G, eng.speed_m_s, direction(xi_c, th_c), eng.Ts, self.k_L)
            shaped = bool(np.any(su != 0.0))
            v_G = v_G + su
        if self.case is None:
            v_cmd, ok = parallel_velocity(e, v_G, eng.speed_m_s)
            mode = "vector"
        else:
            v_cmd, ok = table1_velocity(self.case, e, v_G, eng.speed_m_s)
            mode = f"case{self.case}"
        if not ok:
            mode = "pursuit_fallback"
        elif shaped:
            mode += "+shaping"
        return LawCommand(np.asarray(v_cmd, dtype=float), bool(ok), mode)

    def least_feasible_speed(self, eng: Engagement) -> float | None:
        """The least speed at which :meth:`command` is feasible, in closed form for the
        vector form without the predictive option (None otherwise): ``|g_perp|``, the
        target velocity across the LOS. LOS shaping never changes it: it adds ``s u``
        only while ``|g_perp + s u|^2`` stays within ``v_V^2 - (...)^2 < v_V^2``
        (:func:`los_shaping`), and none when ``|g_perp|`` is over that budget."""
        if self.case is not None or self.predictive:
            return None
        r = np.asarray(eng.p_G, dtype=float) - np.asarray(eng.p_V, dtype=float)
        rho = float(norm(r))
        if rho == 0.0:
            return 0.0
        g_perp = _perp(np.asarray(eng.v_G, dtype=float), r / rho)
        return math.sqrt(float(dot(g_perp, g_perp)))

    def command_batch(self, eng: Engagement) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`command` for a batch of engagements (arrays with a leading batch axis,
        one ``k`` and ``t_s``): ``(v_cmd (B, 3), feasible (B,))``."""
        r = np.asarray(eng.p_G, dtype=float) - np.asarray(eng.p_V, dtype=float)
        rho = norm(r)
        at_target = rho == 0.0
        e = r / np.where(at_target, 1.0, rho)[:, None]
        v_G = np.asarray(eng.v_G, dtype=float)
        speed = eng.speed_m_s
        if self.predictive:
            v_G = predicted_target_velocity(e, rho, v_G, np.asarray(eng.a_G, dtype=float),
                                            speed)
        if self.los_pitch is not None or self.los_yaw is not None:
            xi_now, th_now = los_angles(e)
            xi_c = (np.broadcast_to(float(self.los_pitch(eng.k, eng.t_s)), rho.shape)
                    if self.los_pitch else xi_now)
            th_c = (np.broadcast_to(float(self.los_yaw(eng.k, eng.t_s)), rho.shape)
                    if self.los_yaw else th_now)
            v_G = v_G + los_shaping(e, rho, v_G, speed, direction(xi_c, th_c), eng.Ts,
                                    self.k_L)
        if self.case is None:
            v_cmd, ok = parallel_velocity(e, v_G, speed)
        else:
            v_cmd, ok = table1_velocity_batch(self.case, e, v_G, speed)
        return (np.where(at_target[:, None], 0.0, v_cmd),
                np.where(at_target, True, ok))
