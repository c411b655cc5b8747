"""The vectorized clearance is the brute-force clearance, exactly (issue 15)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.obstacle_scenes import random_points

import obstacles.clearance_field as cf
from obstacles.brute_force import point_box_distance_sq
from obstacles.clearance_field import ClearanceField
from obstacles.decomposition import decompose
from obstacles.primitives import Box, Cylinder, Sphere


def _random_shapes(rng: np.random.Generator, n: int, size_m: float) -> list:
    shapes: list = []
    for _ in range(n):
        c = rng.uniform(0.0, size_m, 3)
        kind = int(rng.integers(3))
        if kind == 0:
            shapes.append(Sphere(c, rng.uniform(0.3, 4.0)))
        elif kind == 1:
            shapes.append(Box(c, rng.uniform(0.2, 8.0, 3)))
        else:
            shapes.append(Cylinder(c, rng.uniform(0.3, 3.0), rng.uniform(1.0, 10.0)))
    return shapes


def _brute(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    return np.array([math.sqrt(float(point_box_distance_sq(p, boxes).min())) for p in points])


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("k_nearest", [1, 8])
def test_matches_brute_force_on_random_fields(seed, k_nearest):
    """k_nearest = 1 sends most points through the ball-query fallback."""
    rng = np.random.default_rng(seed)
    res = [1.0, 0.5, 0.7][seed % 3]
    d = decompose(_random_shapes(rng, int(rng.integers(3, 15)), 25.0), res,
                  bounds_m=[[0.0, 0.0, 0.0], [25.0, 25.0, 12.0]])
    occ = d.occupied_boxes_m
    assert len(np.unique(d.occupied_level)) > 1  # several groups (octree levels)
    field = ClearanceField(occ, k_nearest=k_nearest)
    b = d.bounds_m
    pts = np.concatenate([
        random_points(rng, b + np.array([[-5.0], [5.0]]), 600),  # also outside the bounds
        occ[rng.integers(len(occ), size=100), 0] + rng.uniform(-1.0, 1.0, (100, 3)),  # near
        occ[rng.integers(len(occ), size=50), 0],  # on corners
    ])
    got = field.distance_m(pts)
    want = _brute(pts, occ)
    assert int(np.sum(np.abs(got - want) > 1e-9)) == 0
    # the merged boxes have the same union, so the same clearance
    merged = ClearanceField(d.merged_occupied_boxes_m, k_nearest=k_nearest)
    assert int(np.sum(np.abs(merged.distance_m(pts) - want) > 1e-9)) == 0
    # with a range: exact within it, inf beyond
    for max_range in (0.5, 2.0, 6.0):
        got = field.distance_m(pts, max_range_m=max_range)
        near = want <= max_range
        assert int(np.sum(np.abs(got[near] - want[near]) > 1e-9)) == 0
        assert np.all(np.isinf(got[~near]))


def test_inside_is_zero_and_no_boxes_is_inf():
    field = ClearanceField(np.array([[[0.0, 0.0, 0.0], [2.0, 2.0, 2.0]]]))
    got = field.distance_m([[1.0, 1.0, 1.0], [2.0, 2.0, 2.0], [5.0, 2.0, 2.0]])
    assert got.tolist() == [0.0, 0.0, 3.0]
    assert ClearanceField(np.zeros((0, 2, 3))).distance_m([[0.0, 0.0, 0.0]]).tolist() == [
        math.inf]


def test_many_points_in_chunks(monkeypatch):
    """More points than one chunk: the same answer as chunk by chunk."""
    rng = np.random.default_rng(5)
    d = decompose(_random_shapes(rng, 6, 20.0), 1.0, bounds_m=[[0, 0, 0], [20, 20, 10]])
    field = ClearanceField.of(d)
    pts = random_points(rng, d.bounds_m, 2000)
    want = field.distance_m(pts)
    monkeypatch.setattr(cf, "CHUNK", 300)
    assert np.array_equal(field.distance_m(pts), want)
