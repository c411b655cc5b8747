"""Frames, directions and line-of-sight (LOS) geometry.

The guidance core works in the paper's inertial frame I: ENU, z up (docs/spec/guidance-math.md §1).
MAVLink local frames are NED; :func:`enu_to_ned` / :func:`ned_to_enu` are the only
place where the two meet. Every function accepts arrays whose last axis has length 3
and broadcasts over leading axes, so a batch of engagements goes through in one call.

Glossary: ``xi_L`` LOS pitch, ``vartheta_L`` LOS yaw, ``M_IL`` rotation I -> LOS frame
(eq 19); see ``guidance/GLOSSARY.md``.
"""

from __future__ import annotations

import math
from typing import cast, overload

import numpy as np

_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def enu_to_ned(v: np.ndarray) -> np.ndarray:
    """(east, north, up) -> (north, east, down). Its own inverse."""
    return np.asarray(v, dtype=float) @ _ENU_NED.T


def ned_to_enu(v: np.ndarray) -> np.ndarray:
    """(north, east, down) -> (east, north, up)."""
    return np.asarray(v, dtype=float) @ _ENU_NED.T


def direction(elevation_rad: np.ndarray | float, azimuth_rad: np.ndarray | float) -> np.ndarray:
    """``d(a, b) = (cos a cos b, cos a sin b, sin a)`` (docs/spec/guidance-math.md §1, eqs 1-2)."""
    if isinstance(elevation_rad, float | int) and isinstance(azimuth_rad, float | int):
        ca = math.cos(elevation_rad)  # scalar fast path: the per-step hot loop
        return np.array([ca * math.cos(azimuth_rad), ca * math.sin(azimuth_rad),
                         math.sin(elevation_rad)])
    a = np.asarray(elevation_rad, dtype=float)
    b = np.asarray(azimuth_rad, dtype=float)
    ca = np.cos(a)
    return np.stack([ca * np.cos(b), ca * np.sin(b), np.sin(a)], axis=-1)


def angles(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Elevation and azimuth of ``v``: ``(atan2(v_z, hypot(v_x, v_y)), atan2(v_y, v_x))``."""
    v = np.asarray(v, dtype=float)
    return np.arctan2(v[..., 2], np.hypot(v[..., 0], v[..., 1])), np.arctan2(v[..., 1], v[..., 0])


def _is_vec3(a: np.ndarray) -> bool:
    return a.shape == (3,) and a.dtype == np.float64


def norm(v: np.ndarray) -> np.ndarray:
    """``|v|`` over the last axis. One 3-vector is summed in Python floats, in numpy's
    order (``(x0 + x1) + x2``, the same bits as ``np.sum``; the step calls this tens of
    times, where numpy's per-call overhead cost more than the arithmetic)."""
    v = np.asarray(v)
    if _is_vec3(v):
        x0, x1, x2 = v.tolist()
        # a numpy scalar, as np.sum gives: it indexes and broadcasts like a 0-d array
        return cast(np.ndarray, np.float64(math.sqrt((x0 * x0 + x1 * x1) + x2 * x2)))
    return np.sqrt(np.sum(v**2, axis=-1))


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a . b`` over the last axis (one pair of 3-vectors as in :func:`norm`)."""
    a, b = np.asarray(a), np.asarray(b)
    if _is_vec3(a) and _is_vec3(b):
        a0, a1, a2 = a.tolist()
        b0, b1, b2 = b.tolist()
        return cast(np.ndarray, np.float64((a0 * b0 + a1 * b1) + a2 * b2))
    return np.sum(a * b, axis=-1)


def unit(v: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
    """``v / |v|``; where ``|v|`` is 0 the result is ``fallback`` (default +x)."""
    v = np.asarray(v, dtype=float)
    n = norm(v)[..., None]
    fb = np.array([1.0, 0.0, 0.0]) if fallback is None else np.asarray(fallback, dtype=float)
    safe = np.where(n > 0.0, n, 1.0)
    return np.where(n > 0.0, v / safe, fb)


def los_angles(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """LOS pitch ``xi_L`` and yaw ``vartheta_L`` of ``r = p_G - p_V`` (§1)."""
    return angles(r)


def M_IL(xi_L: np.ndarray | float, vartheta_L: np.ndarray | float) -> np.ndarray:
    """Rotation from inertial to LOS components, eq (19): rows e1, e2, e3.

    ``e1 = d(xi_L, vartheta_L)`` (along the LOS), ``e2 = (-sin th, cos th, 0)``,
    ``e3 = (-sin xi cos th, -sin xi sin th, cos xi)``; ``v^L = M_IL v^I`` and
    ``M_IL^-1 = M_IL^T`` (docs/spec/guidance-math.md §1).
    """
    if isinstance(xi_L, float | int) and isinstance(vartheta_L, float | int):
        cx, sx = math.cos(xi_L), math.sin(xi_L)
        ct, st = math.cos(vartheta_L), math.sin(vartheta_L)
        return np.array([[cx * ct, cx * st, sx], [-st, ct, 0.0], [-sx * ct, -sx * st, cx]])
    xi = np.asarray(xi_L, dtype=float)
    th = np.asarray(vartheta_L, dtype=float)
    cx, sx, ct, st = np.cos(xi), np.sin(xi), np.cos(th), np.sin(th)
    zero = np.zeros_like(cx * ct)
    e1 = np.stack([cx * ct, cx * st, sx + zero], axis=-1)
    e2 = np.stack([-st + zero, ct + zero, zero], axis=-1)
    e3 = np.stack([-sx * ct, -sx * st, cx + zero], axis=-1)
    return np.stack([e1, e2, e3], axis=-2)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis (a hand-written 3-vector path: ``np.cross`` costs
    tens of microseconds per call, a large share of one navigation step)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.ndim == 1 and b.ndim == 1:
        return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                         a[0] * b[1] - a[1] * b[0]])
    return np.cross(a, b)


def rotate(v: np.ndarray, axis_unit: np.ndarray, angle_rad: np.ndarray | float) -> np.ndarray:
    """Rodrigues rotation of ``v`` about the unit ``axis_unit`` by ``angle_rad``."""
    v = np.asarray(v, dtype=float)
    k = np.asarray(axis_unit, dtype=float)
    a = np.asarray(angle_rad, dtype=float)[..., None]
    return v * np.cos(a) + cross(k, v) * np.sin(a) + k * dot(k, v)[..., None] * (1 - np.cos(a))


@overload
def wrap_pi(angle_rad: float) -> np.float64: ...
@overload
def wrap_pi(angle_rad: np.ndarray) -> np.ndarray: ...


def wrap_pi(angle_rad: np.ndarray | float) -> np.ndarray | np.float64:
    """Wrap onto (-pi, pi]: a Python number gives an ``np.float64`` (by
    ``math.remainder``), an array an array."""
    if isinstance(angle_rad, float | int):
        r = math.remainder(angle_rad, 2 * math.pi)  # in [-pi, pi]
        return np.float64(math.pi if r == -math.pi else r)
    a = np.asarray(angle_rad, dtype=float)
    w = np.remainder(a + np.pi, 2 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)
