"""Obstacle shapes of a mission (docs/spec/mission-format.md ``obstacles:``), ENU metres, z up.

The three closed solids the paper's §4.2 obstacle step (eq 27, docs/spec/guidance-math.md §13)
has to keep the vehicle out of:

- :class:`Sphere` ``(center_m, radius_m)``;
- :class:`Box` ``(center_m, size_m)``, axis-aligned, ``size_m`` = edge lengths;
- :class:`Cylinder` ``(center_m, radius_m, height_m)``, axis along z, ``center_m`` at
  mid-height.

Each has the exact signed distance to a point (:meth:`distance_to_point`, negative
inside), an exact closed point test (:meth:`contains`) and an exact closed test
against an axis-aligned box (:meth:`intersects_box`; sphere: clamp distance; box:
interval overlap; z-cylinder: z-interval overlap and the 2-D circle-rectangle clamp
distance, which is exact because the cylinder is a product of a disc and an interval,
like the box). ``tol_m`` widens the box test (conservative, used by the decomposition).

The same tests exist vectorised over many (cell, shape) pairs (:func:`pairs_intersect`,
:func:`pairs_contain_box`) for :mod:`obstacles.decomposition`.

This package must not import ``companion`` (imports flow companion -> obstacles):
:func:`primitives_from_specs` converts any objects with the same attribute names
(``center_m``, ``radius_m``, ``size_m``, ``height_m``), e.g. the mission's
``SphereSpec`` / ``BoxSpec`` / ``CylinderSpec``, by duck typing.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np


def _vec3(x: Any, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite numbers, got {x!r}")
    return a


def _positive(x: Any, name: str) -> float:
    v = float(x)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be a finite number > 0, got {x!r}")
    return v


@dataclass(frozen=True, eq=False)
class Sphere:
    """Closed ball ``|p - center_m| <= radius_m``."""

    center_m: np.ndarray
    radius_m: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_m", _vec3(self.center_m, "sphere center"))
        object.__setattr__(self, "radius_m", _positive(self.radius_m, "sphere radius"))

    @property
    def aabb_m(self) -> np.ndarray:
        """Bounding box ``[[lo], [hi]]``."""
        return np.stack([self.center_m - self.radius_m, self.center_m + self.radius_m])

    def distance_to_point(self, p_m: Any) -> float:
        """Signed distance, m (negative inside)."""
        return float(np.linalg.norm(np.asarray(p_m, float) - self.center_m) - self.radius_m)

    def contains(self, p_m: Any) -> bool:
        return self.distance_to_point(p_m) <= 0.0

    def intersects_box(self, lo_m: Any, hi_m: Any, tol_m: float = 0.0) -> bool:
        """Exact: the clamp (closest-point) distance from the centre to the box <= r."""
        q = np.clip(self.center_m, np.asarray(lo_m, float), np.asarray(hi_m, float))
        d2 = float(np.sum((q - self.center_m) ** 2))
        return d2 <= (self.radius_m + tol_m) ** 2


@dataclass(frozen=True, eq=False)
class Box:
    """Closed axis-aligned box ``|p - center_m| <= size_m / 2`` per axis."""

    center_m: np.ndarray
    size_m: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_m", _vec3(self.center_m, "box center"))
        size = _vec3(self.size_m, "box size")
        if np.any(size <= 0.0):
            raise ValueError(f"box size must be > 0 on every axis, got {self.size_m!r}")
        object.__setattr__(self, "size_m", size)

    @property
    def aabb_m(self) -> np.ndarray:
        h = 0.5 * self.size_m
        return np.stack([self.center_m - h, self.center_m + h])

    def distance_to_point(self, p_m: Any) -> float:
        """Exact signed distance of an axis-aligned box, m (negative inside)."""
        q = np.abs(np.asarray(p_m, float) - self.center_m) - 0.5 * self.size_m
        outside = float(np.linalg.norm(np.maximum(q, 0.0)))
        inside = min(float(np.max(q)), 0.0)
        return outside + inside

    def contains(self, p_m: Any) -> bool:
        return bool(np.all(np.abs(np.asarray(p_m, float) - self.center_m) <= 0.5 * self.size_m))

    def intersects_box(self, lo_m: Any, hi_m: Any, tol_m: float = 0.0) -> bool:
        """Exact: the two closed intervals overlap on every axis."""
        a = self.aabb_m
        lo, hi = np.asarray(lo_m, float), np.asarray(hi_m, float)
        return bool(np.all(lo <= a[1] + tol_m) and np.all(a[0] - tol_m <= hi))


@dataclass(frozen=True, eq=False)
class Cylinder:
    """Closed z-axis cylinder: ``|p_xy - c_xy| <= radius_m`` and ``|p_z - c_z| <= h/2``."""

    center_m: np.ndarray
    radius_m: float
    height_m: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_m", _vec3(self.center_m, "cylinder center"))
        object.__setattr__(self, "radius_m", _positive(self.radius_m, "cylinder radius"))
        object.__setattr__(self, "height_m", _positive(self.height_m, "cylinder height"))

    @property
    def aabb_m(self) -> np.ndarray:
        h = np.array([self.radius_m, self.radius_m, 0.5 * self.height_m])
        return np.stack([self.center_m - h, self.center_m + h])

    def distance_to_point(self, p_m: Any) -> float:
        """Exact signed distance (disc x interval), m (negative inside)."""
        d = np.asarray(p_m, float) - self.center_m
        q_r = math.hypot(d[0], d[1]) - self.radius_m
        q_z = abs(d[2]) - 0.5 * self.height_m
        outside = math.hypot(max(q_r, 0.0), max(q_z, 0.0))
        return outside + min(max(q_r, q_z), 0.0)

    def contains(self, p_m: Any) -> bool:
        return self.distance_to_point(p_m) <= 0.0

    def intersects_box(self, lo_m: Any, hi_m: Any, tol_m: float = 0.0) -> bool:
        """Exact: z-intervals overlap and the disc meets the box's xy rectangle."""
        lo, hi = np.asarray(lo_m, float), np.asarray(hi_m, float)
        zc, hz = self.center_m[2], 0.5 * self.height_m
        if lo[2] > zc + hz + tol_m or hi[2] < zc - hz - tol_m:
            return False
        q = np.clip(self.center_m[:2], lo[:2], hi[:2])
        return float(np.sum((q - self.center_m[:2]) ** 2)) <= (self.radius_m + tol_m) ** 2


Primitive = Sphere | Box | Cylinder


def primitive_from_spec(spec: Any) -> Primitive:
    """One shape from an object with the mission spec's attribute names (duck typing).

    ``height_m`` -> :class:`Cylinder`; ``size_m`` -> :class:`Box`; ``radius_m`` alone
    -> :class:`Sphere`. The project's own shapes pass through unchanged.
    """
    if isinstance(spec, Sphere | Box | Cylinder):
        return spec
    if hasattr(spec, "height_m"):
        return Cylinder(spec.center_m, spec.radius_m, spec.height_m)
    if hasattr(spec, "size_m"):
        return Box(spec.center_m, spec.size_m)
    if hasattr(spec, "radius_m"):
        return Sphere(spec.center_m, spec.radius_m)
    raise TypeError(f"not an obstacle (needs center_m and radius_m / size_m): {spec!r}")


def primitives_from_specs(specs: Iterable[Any]) -> list[Primitive]:
    """Shapes from the mission's obstacle specs (or anything with the same attributes)."""
    return [primitive_from_spec(s) for s in specs]


# ----------------------------------------------------------------------------------
# Vectorised forms, over K (cell, shape) pairs: lo, hi are (K, 3) cell bounds.


def pack(shapes: list[Primitive]) -> dict[str, np.ndarray]:
    """Parameters of each kind stacked for the vectorised tests.

    ``sphere``: (n, 4) ``[cx, cy, cz, r]``; ``box``: (n, 6) ``[lo, hi]``; ``cylinder``:
    (n, 5) ``[cx, cy, z_lo, z_hi, r]``.
    """
    sph = [np.r_[s.center_m, s.radius_m] for s in shapes if isinstance(s, Sphere)]
    box = [s.aabb_m.reshape(-1) for s in shapes if isinstance(s, Box)]
    cyl = [np.r_[s.center_m[:2], s.center_m[2] - 0.5 * s.height_m,
                 s.center_m[2] + 0.5 * s.height_m, s.radius_m]
           for s in shapes if isinstance(s, Cylinder)]
    return {
        "sphere": np.array(sph, float).reshape(-1, 4),
        "box": np.array(box, float).reshape(-1, 6),
        "cylinder": np.array(cyl, float).reshape(-1, 5),
    }


def pairs_intersect(kind: str, prm: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                    tol_m: float) -> np.ndarray:
    """Closed box-shape intersection for each pair, widened by ``tol_m`` (conservative)."""
    if kind == "sphere":
        c, r = prm[:, :3], prm[:, 3] + tol_m
        d = np.clip(c, lo, hi) - c
        return np.einsum("ij,ij->i", d, d) <= r * r
    if kind == "box":
        return np.all((lo <= prm[:, 3:] + tol_m) & (prm[:, :3] - tol_m <= hi), axis=1)
    if kind == "cylinder":
        c, r = prm[:, :2], prm[:, 4] + tol_m
        z_ok = (lo[:, 2] <= prm[:, 3] + tol_m) & (prm[:, 2] - tol_m <= hi[:, 2])
        d = np.clip(c, lo[:, :2], hi[:, :2]) - c
        return z_ok & (np.einsum("ij,ij->i", d, d) <= r * r)
    raise ValueError(kind)


def pairs_contain_box(kind: str, prm: np.ndarray, lo: np.ndarray,
                      hi: np.ndarray) -> np.ndarray:
    """The whole closed cell lies inside the shape (all corners inside a convex solid)."""
    if kind == "sphere":
        c, r = prm[:, :3], prm[:, 3]
        far = np.maximum(np.abs(lo - c), np.abs(hi - c))
        return np.einsum("ij,ij->i", far, far) <= r * r
    if kind == "box":
        return np.all((prm[:, :3] <= lo) & (hi <= prm[:, 3:]), axis=1)
    if kind == "cylinder":
        c, r = prm[:, :2], prm[:, 4]
        far = np.maximum(np.abs(lo[:, :2] - c), np.abs(hi[:, :2] - c))
        return ((prm[:, 2] <= lo[:, 2]) & (hi[:, 2] <= prm[:, 3])
                & (np.einsum("ij,ij->i", far, far) <= r * r))
    raise ValueError(kind)
