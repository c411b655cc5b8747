"""Obstacle shapes: exact distances, point tests and box tests (mission ``obstacles:``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from companion.mission.model import BoxSpec, CylinderSpec, SphereSpec
from obstacles.primitives import (
    Box,
    Cylinder,
    Sphere,
    pack,
    pairs_contain_box,
    pairs_intersect,
    primitives_from_specs,
)

coord = st.floats(-20, 20, allow_nan=False)
size = st.floats(0.2, 15, allow_nan=False)


@st.composite
def shapes(draw):
    c = np.array([draw(coord), draw(coord), draw(coord)])
    kind = draw(st.sampled_from(["sphere", "box", "cylinder"]))
    if kind == "sphere":
        return Sphere(c, draw(size))
    if kind == "box":
        return Box(c, [draw(size), draw(size), draw(size)])
    return Cylinder(c, draw(size), draw(size))


@st.composite
def boxes(draw):
    lo = np.array([draw(coord), draw(coord), draw(coord)])
    return lo, lo + np.array([draw(size), draw(size), draw(size)])


def _surface_sample(shape, rng, n=400):
    """Points on the shape's surface (for the distance check)."""
    if isinstance(shape, Sphere):
        u = rng.normal(size=(n, 3))
        return shape.center_m + shape.radius_m * u / np.linalg.norm(u, axis=1, keepdims=True)
    lo, hi = shape.aabb_m
    p = rng.uniform(lo, hi, size=(n, 3))
    if isinstance(shape, Box):
        ax = rng.integers(3, size=n)
        side = rng.integers(2, size=n)
        p[np.arange(n), ax] = np.where(side, hi[ax], lo[ax])
        return p
    a = rng.uniform(0, 2 * np.pi, n)
    rad = np.where(rng.random(n) < 0.5, shape.radius_m,
                   shape.radius_m * np.sqrt(rng.random(n)))
    p[:, 0] = shape.center_m[0] + rad * np.cos(a)
    p[:, 1] = shape.center_m[1] + rad * np.sin(a)
    cap = rad < shape.radius_m
    p[cap, 2] = np.where(rng.random(int(cap.sum())) < 0.5, lo[2], hi[2])
    return p


@settings(max_examples=60, deadline=None)
@given(shapes(), st.integers(0, 2**31))
def test_signed_distance_is_exact(shape, seed):
    rng = np.random.default_rng(seed)
    lo, hi = shape.aabb_m
    pts = rng.uniform(lo - 5, hi + 5, size=(30, 3))
    surf = _surface_sample(shape, rng, 4000)
    for p in pts:
        d = shape.distance_to_point(p)
        near = np.min(np.linalg.norm(surf - p, axis=1))
        assert shape.contains(p) == (d <= 0)
        # |d| is the distance to the surface: never more than a surface sample's, and
        # close to the best sample (dense sampling)
        assert abs(d) <= near + 1e-9
        assert abs(d) >= near - 0.25 * max(shape.aabb_m[1] - shape.aabb_m[0])


def test_signed_distance_known_values():
    assert Sphere([0, 0, 0], 2).distance_to_point([3, 4, 0]) == pytest.approx(3.0)
    assert Sphere([0, 0, 0], 2).distance_to_point([0.5, 0, 0]) == pytest.approx(-1.5)
    b = Box([0, 0, 0], [2, 4, 6])
    assert b.distance_to_point([4, 5, 6]) == pytest.approx(math.sqrt(9 + 9 + 9))
    assert b.distance_to_point([0, 0, 0]) == pytest.approx(-1.0)
    assert b.distance_to_point([0.5, 1.9, 0]) == pytest.approx(-0.1)
    c = Cylinder([0, 0, 1], 1, 2)
    assert c.distance_to_point([3, 0, 1]) == pytest.approx(2.0)
    assert c.distance_to_point([0, 0, 5]) == pytest.approx(3.0)
    assert c.distance_to_point([4, 0, 6]) == pytest.approx(5.0)
    assert c.distance_to_point([0, 0, 1.5]) == pytest.approx(-0.5)
    assert c.contains([1, 0, 0]) and not c.contains([1, 0, 2.0001])


def _min_distance_over_box(shape, lo, hi):
    """Independent: minimise the (convex) distance function over the box."""
    best = math.inf
    for x0 in (0.5 * (lo + hi), lo, hi, np.clip(shape.center_m, lo, hi)):
        r = minimize(lambda x: max(shape.distance_to_point(x), -1e3), x0, method="L-BFGS-B",
                     bounds=list(zip(lo, hi, strict=True)))
        best = min(best, float(r.fun))
    return best


@settings(max_examples=150, deadline=None)
@given(shapes(), boxes())
def test_intersects_box_is_exact(shape, box):
    lo, hi = box
    m = _min_distance_over_box(shape, lo, hi)
    got = shape.intersects_box(lo, hi)
    if m < -1e-6:
        assert got
    elif m > 1e-6:
        assert not got
    # the vectorised pair test used by the decomposition says the same
    kind = type(shape).__name__.lower()
    prm = pack([shape])[kind]
    assert bool(pairs_intersect(kind, prm, lo[None], hi[None], 0.0)[0]) == got


@settings(max_examples=150, deadline=None)
@given(shapes(), boxes(), st.integers(0, 2**31))
def test_contains_box_means_every_point_inside(shape, box, seed):
    lo, hi = box
    kind = type(shape).__name__.lower()
    inside = bool(pairs_contain_box(kind, pack([shape])[kind], lo[None], hi[None])[0])
    corners = np.array([[(lo, hi)[(i >> a) & 1][a] for a in range(3)] for i in range(8)])
    pts = np.concatenate([corners, np.random.default_rng(seed).uniform(lo, hi, (50, 3))])
    all_in = all(shape.contains(p) for p in pts)
    if inside:
        assert all_in
    elif all(shape.contains(c) for c in corners):
        pytest.fail("all corners inside a convex solid but the box is not 'contained'")


def test_touching_counts_as_intersecting():
    # closed sets: a face, an edge and a corner contact all intersect
    b = Box([0.5, 0.5, 0.5], [1, 1, 1])
    assert b.intersects_box([1, 0, 0], [2, 1, 1])
    assert b.intersects_box([1, 1, 0], [2, 2, 1])
    assert b.intersects_box([1, 1, 1], [2, 2, 2])
    assert not b.intersects_box([1 + 1e-9, 0, 0], [2, 1, 1])
    s = Sphere([0, 0, 0], 1)
    assert s.intersects_box([1, -1, -1], [2, 1, 1])
    assert not s.intersects_box([1 + 1e-9, -1, -1], [2, 1, 1])
    # cylinder: the box corner near the rim at 45 degrees
    c = Cylinder([0, 0, 0], 1, 2)
    k = 1 / math.sqrt(2)
    assert c.intersects_box([k, k, 0.9], [2, 2, 3])
    assert not c.intersects_box([k + 1e-6, k + 1e-6, 0.9], [2, 2, 3])
    assert not c.intersects_box([0, 0, 1 + 1e-9], [1, 1, 2])


def test_specs_convert_by_attributes():
    specs = [SphereSpec(np.array([1.0, 2, 3]), 4.0),
             BoxSpec(np.array([0.0, 0, 5]), np.array([1.0, 2, 3])),
             CylinderSpec(np.array([0.0, 1, 2]), 0.5, 3.0)]
    s, b, c = primitives_from_specs(specs)
    assert isinstance(s, Sphere) and s.radius_m == 4.0
    assert isinstance(b, Box) and np.array_equal(b.size_m, [1, 2, 3])
    assert isinstance(c, Cylinder) and c.height_m == 3.0
    assert np.array_equal(c.center_m, [0, 1, 2])
    with pytest.raises(TypeError):
        primitives_from_specs([object()])


@pytest.mark.parametrize("bad", [
    lambda: Sphere([0, 0, 0], -1),
    lambda: Sphere([0, 0], 1),
    lambda: Box([0, 0, 0], [1, 0, 1]),
    lambda: Cylinder([0, 0, math.nan], 1, 1),
    lambda: Cylinder([0, 0, 0], 1, math.inf),
])
def test_invalid_shapes_are_refused(bad):
    with pytest.raises(ValueError):
        bad()
