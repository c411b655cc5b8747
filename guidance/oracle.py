"""The time-optimal lower bound on intercept time (docs/spec/guidance-math.md §7).

``t* = min{t >= 0 : |p_G(t) - p_V0| <= v_max t + R}``: no vehicle of speed <= v_max
can reach the capture sphere earlier, whatever its law, turn rates or obstacles.
Against a constant-velocity target ideal parallel navigation attains it.

Two solvers that agree to ~1e-12 s (tested):

* :func:`oracle_time_piecewise` - target velocity held per step (the discrete model
  of eq 20 and of the mission's targets): on each segment solve
  ``|D + tau V|^2 = (v (t_k + tau) + R)^2`` for the smallest ``tau`` in [0, Ts].
* :func:`oracle_time_continuous` - any continuous trajectory ``p_G(t)`` whose speed is
  bounded by ``v_G_max``: ``g(t) = |p_G(t) - p_V0| - v t - R`` is Lipschitz with
  ``L = v_G_max + v``, so the march ``t <- t + g/L`` never steps past the first root;
  finish with Brent's method on a tight bracket.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.optimize import brentq


def _smallest_root_in(a: float, b: float, c: float, lo: float, hi: float) -> float | None:
    """Smallest root of ``a x^2 + b x + c`` in [lo, hi], robust to ``a ~ 0``."""
    roots: list[float] = []
    if abs(a) < 1e-12 * max(abs(b), abs(c), 1.0):
        if b != 0.0:
            roots.append(-c / b)
    else:
        disc = b * b - 4 * a * c
        if disc < 0.0:
            return None
        sq = math.sqrt(disc)
        q = -0.5 * (b + math.copysign(sq, b))  # numerically stable pair
        if q != 0.0:
            roots += [q / a, c / q]
        else:
            roots += [0.0]
    inside = [x for x in roots if lo - 1e-12 <= x <= hi + 1e-12]
    return max(lo, min(inside)) if inside else None


def oracle_time_piecewise(
    p_G: np.ndarray, Ts: float, p_V0: np.ndarray, v_max: float, R: float, max_time: float
) -> float | None:
    """``p_G[k]`` is the target position at ``t = k Ts``, linear in between."""
    p_G = np.asarray(p_G, dtype=float)
    p_V0 = np.asarray(p_V0, dtype=float)
    D0 = p_G[0] - p_V0
    if float(np.linalg.norm(D0)) <= R:
        return 0.0
    for k in range(len(p_G) - 1):
        t_k = k * Ts
        if t_k > max_time:
            return None
        D = p_G[k] - p_V0
        V = (p_G[k + 1] - p_G[k]) / Ts
        c0 = v_max * t_k + R
        a = float(V @ V) - v_max**2
        b = 2.0 * (float(D @ V) - v_max * c0)
        c = float(D @ D) - c0**2
        tau = _smallest_root_in(a, b, c, 0.0, Ts)
        if tau is not None:
            t = t_k + tau
            return t if t <= max_time else None
    return None


def oracle_time_continuous(
    p_G_of_t: Callable[[float], np.ndarray],
    p_V0: np.ndarray,
    v_max: float,
    R: float,
    v_G_max: float,
    max_time: float,
    max_iterations: int = 100_000,
) -> float | None:
    """General trajectory: Lipschitz march, then Brent's method (§7).

    Each march step ``t <- t + g(t)/L`` stays at or before the first root. After every
    step a secant estimate of the root, ``b = t + 2 g(t)/s`` with ``s`` the observed
    descent rate of ``g``, is tried as the far end of a bracket; once ``g(b) <= 0`` Brent's
    method finishes on ``[t, b]``. The bracket is a few march steps long at most, so the
    root found is the first one unless ``g`` dips below zero and back within it.
    """
    p_V0 = np.asarray(p_V0, dtype=float)

    def g(t: float) -> float:
        return float(np.linalg.norm(np.asarray(p_G_of_t(t)) - p_V0)) - v_max * t - R

    L = v_G_max + v_max
    t, gt = 0.0, g(0.0)
    if gt <= 0.0:
        return 0.0
    t_prev, g_prev = math.nan, math.nan
    for _ in range(max_iterations):
        if g_prev > gt:
            b = t + 2.0 * gt * (t - t_prev) / (g_prev - gt)
            if b <= max_time and g(b) <= 0.0:
                return float(brentq(g, t, b, xtol=1e-13, rtol=4 * np.finfo(float).eps))
        t_prev, g_prev = t, gt
        t = t + gt / L
        if t > max_time:
            return None
        gt = g(t)
        if gt <= 0.0:
            return t
    return None
