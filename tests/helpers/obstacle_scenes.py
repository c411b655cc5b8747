"""Scenes and small oracles shared by the obstacle-map tests (imported by name)."""

from __future__ import annotations

import numpy as np

from obstacles.primitives import Box, Cylinder, Sphere

# A small world with every kind of shape, shapes touching each other, a one-cell-thick
# wall, a resolution that does not divide the bounds, and grid-aligned faces.
SCENE = [
    Sphere([0.0, 0.0, 10.0], 5.3),
    Sphere([4.0, 3.0, 12.0], 2.2),  # overlaps the first: cells covered by two shapes
    Box([20.0, 0.0, 5.0], [4.0, 30.0, 10.0]),
    Box([0.0, 20.0, 10.0], [30.0, 0.3, 20.0]),  # thin wall (thinner than a cell)
    Cylinder([-20.0, 5.0, 10.0], 3.0, 20.0),
    Cylinder([-10.0, -20.0, 2.5], 6.5, 5.0),
]
SCENE_BOUNDS = np.array([[-33.2, -31.0, -1.0], [34.0, 31.3, 29.7]])
SCENE_RES = 0.7


def random_points(rng: np.random.Generator, bounds: np.ndarray, n: int) -> np.ndarray:
    return rng.uniform(bounds[0], bounds[1], size=(n, 3))


def cells_containing(points: np.ndarray, boxes: np.ndarray, chunk: int = 100) -> np.ndarray:
    """(n,) number of half-open boxes [lo, hi) holding each point."""
    out = np.zeros(len(points), np.int64)
    lo, hi = boxes[None, :, 0], boxes[None, :, 1]
    for s in range(0, len(points), chunk):
        p = points[s:s + chunk, None, :]
        out[s:s + chunk] = np.sum(np.all((lo <= p) & (p < hi), axis=2), axis=1)
    return out


def in_closed_boxes(points: np.ndarray, boxes: np.ndarray, chunk: int = 100) -> np.ndarray:
    """(n,) whether each point lies in some closed box."""
    out = np.zeros(len(points), bool)
    lo, hi = boxes[None, :, 0], boxes[None, :, 1]
    for s in range(0, len(points), chunk):
        p = points[s:s + chunk, None, :]
        out[s:s + chunk] = np.any(np.all((lo <= p) & (p <= hi), axis=2), axis=1)
    return out
