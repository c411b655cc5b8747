"""Baseline laws of docs/spec/guidance-math.md §7, with the same interface as parallel navigation.

All fly at the commanded constant speed and use the LOS rate vector
``Omega = r x (v_G - v_V) / rho^2`` and the closing speed ``V_c = -rho_dot``.

* PPN: ``u_dot = N Omega x u`` (u the unit velocity), integrated as an exact rotation
  by ``N |Omega| Ts`` about ``Omega`` each step.
* APN (TPN-style): ``a = N V_c Omega x e + (N/2) a_G_perp`` (``a_G_perp`` the target
  acceleration normal to the LOS), projected normal to the vehicle velocity and
  integrated as a rotation; with ``a_G = 0`` it is TPN. It needs a smoothed ``a_G``
  (finite differences diverge), which the estimator provides.
* Pure pursuit: ``v_V e``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from guidance.frames import cross, dot, norm, rotate, unit
from guidance.law import Engagement, LawCommand


def _geometry(eng: Engagement) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    r = np.asarray(eng.p_G, dtype=float) - np.asarray(eng.p_V, dtype=float)
    rho = float(norm(r))
    e = r / rho if rho > 0 else np.array([1.0, 0.0, 0.0])
    v_rel = np.asarray(eng.v_G, dtype=float) - np.asarray(eng.v_V, dtype=float)
    Omega = cross(r, v_rel) / rho**2 if rho > 0 else np.zeros(3)
    return e, rho, v_rel, Omega


def _geometry_batch(eng: Engagement) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_geometry` over a leading batch axis."""
    r = np.asarray(eng.p_G, dtype=float) - np.asarray(eng.p_V, dtype=float)
    rho = norm(r)
    pos = rho > 0.0
    safe = np.where(pos, rho, 1.0)
    e = np.where(pos[:, None], r / safe[:, None], np.array([1.0, 0.0, 0.0]))
    v_rel = np.asarray(eng.v_G, dtype=float) - np.asarray(eng.v_V, dtype=float)
    Omega = np.where(pos[:, None], cross(r, v_rel) / (safe**2)[:, None], 0.0)
    return e, rho, v_rel, Omega


def _flight_direction_batch(eng: Engagement, e: np.ndarray) -> np.ndarray:
    v = np.asarray(eng.v_V, dtype=float)
    return np.where((norm(v) > 1e-9)[:, None], unit(v), e)


def _turn_batch(u: np.ndarray, a_perp: np.ndarray, speed: float, Ts: float) -> np.ndarray:
    """:func:`_turn` over a leading batch axis."""
    mag = norm(a_perp)
    turn = (mag >= 1e-12) & (speed > 0.0)
    with np.errstate(all="ignore"):
        axis = unit(cross(u, a_perp))
        turned = rotate(u, axis, mag / speed * Ts)
    return np.where(turn[:, None], turned, u)


def _flight_direction(eng: Engagement, e: np.ndarray) -> np.ndarray:
    v = np.asarray(eng.v_V, dtype=float)
    return unit(v) if norm(v) > 1e-9 else e


def _turn(u: np.ndarray, a_perp: np.ndarray, speed: float, Ts: float) -> np.ndarray:
    """Rotate unit ``u`` by the normal acceleration ``a_perp`` over ``Ts``."""
    mag = float(norm(a_perp))
    if mag < 1e-12 or speed <= 0.0:
        return u
    axis = unit(cross(u, a_perp))
    return rotate(u, axis, mag / speed * Ts)


@dataclass(frozen=True)
class PurePursuit:
    name: str = "pure_pursuit"

    def command(self, eng: Engagement) -> LawCommand:
        e, _, _, _ = _geometry(eng)
        return LawCommand(eng.speed_m_s * e, True, "pursuit")

    def command_batch(self, eng: Engagement) -> tuple[np.ndarray, np.ndarray]:
        e, _, _, _ = _geometry_batch(eng)
        return eng.speed_m_s * e, np.ones(len(e), dtype=bool)


@dataclass(frozen=True)
class PPN:
    N: float = 3.0
    name: str = "ppn"

    def command(self, eng: Engagement) -> LawCommand:
        e, _, _, Omega = _geometry(eng)
        u = _flight_direction(eng, e)
        w = float(norm(Omega))
        if w > 0.0:
            u = rotate(u, Omega / w, self.N * w * eng.Ts)
        return LawCommand(eng.speed_m_s * u, True, "ppn")

    def command_batch(self, eng: Engagement) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`command` over a leading batch axis: ``(v_cmd (B, 3), feasible (B,))``."""
        e, _, _, Omega = _geometry_batch(eng)
        u = _flight_direction_batch(eng, e)
        w = norm(Omega)
        turn = w > 0.0
        axis = Omega / np.where(turn, w, 1.0)[:, None]
        u = np.where(turn[:, None], rotate(u, axis, self.N * w * eng.Ts), u)
        return eng.speed_m_s * u, np.ones(len(e), dtype=bool)


@dataclass(frozen=True)
class APN:
    N: float = 3.0
    name: str = "apn"

    def command(self, eng: Engagement) -> LawCommand:
        e, _, v_rel, Omega = _geometry(eng)
        V_c = -float(dot(e, v_rel))
        a = self.N * V_c * cross(Omega, e)
        a_G = np.asarray(eng.a_G, dtype=float)
        a = a + 0.5 * self.N * (a_G - dot(a_G, e) * e)
        u = _flight_direction(eng, e)
        a_perp = a - dot(a, u) * u
        return LawCommand(eng.speed_m_s * _turn(u, a_perp, eng.speed_m_s, eng.Ts), True, "apn")

    def command_batch(self, eng: Engagement) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`command` over a leading batch axis: ``(v_cmd (B, 3), feasible (B,))``."""
        e, _, v_rel, Omega = _geometry_batch(eng)
        V_c = -dot(e, v_rel)
        a = self.N * V_c[:, None] * cross(Omega, e)
        a_G = np.asarray(eng.a_G, dtype=float)
        a = a + 0.5 * self.N * (a_G - dot(a_G, e)[:, None] * e)
        u = _flight_direction_batch(eng, e)
        a_perp = a - dot(a, u)[:, None] * u
        u = _turn_batch(u, a_perp, eng.speed_m_s, eng.Ts)
        return eng.speed_m_s * u, np.ones(len(e), dtype=bool)
