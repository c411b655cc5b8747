"""The reference checker: exact segment-box distance, clearance, nearest free cell."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from obstacles.brute_force import (
    capsule_aabb_candidates,
    capsule_hits,
    clearance_m,
    lattice_distance_sq,
    nearest_lattice_point,
    point_box_distance_sq,
    segment_box_distance_sq,
)

coord = st.floats(-10, 10, allow_nan=False)
size = st.floats(0.01, 6, allow_nan=False)
vec = st.tuples(coord, coord, coord)


def _golden_min(p0, p1, box, iters=200):
    """Independent: golden-section search of the convex f(t) = dist(x(t), box)."""
    lo, hi = box

    def f(t):
        x = p0 + t * (p1 - p0)
        g = np.maximum(np.maximum(lo - x, 0), x - hi)
        return float(np.sqrt(g @ g))

    a, b = 0.0, 1.0
    k = (math.sqrt(5) - 1) / 2
    c, d = b - k * (b - a), a + k * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(iters):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - k * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + k * (b - a)
            fd = f(d)
    return min(f(0.0), f(1.0), f(0.5 * (a + b)))


@settings(max_examples=300, deadline=None)
@given(vec, vec, vec, st.tuples(size, size, size))
def test_segment_box_distance_is_exact(p0, p1, lo, ext):
    p0, p1, lo = np.array(p0), np.array(p1), np.array(lo)
    box = np.stack([lo, lo + np.array(ext)])
    got = math.sqrt(segment_box_distance_sq(p0, p1, box[None])[0])
    want = _golden_min(p0, p1, box)
    assert got <= want + 1e-9  # never above the true minimum ...
    assert got >= want - 1e-9  # ... nor below it


def test_segment_box_distance_special_cases():
    box = np.array([[[0.0, 0, 0], [1, 1, 1]]])
    # through the box
    assert segment_box_distance_sq([-1, 0.5, 0.5], [2, 0.5, 0.5], box)[0] == 0
    # parallel to a face at height 2
    assert segment_box_distance_sq([-5, 0.5, 3], [5, 0.5, 3], box)[0] == 4
    # passing an edge diagonally: nearest at the edge x = 1, z = 1
    d2 = segment_box_distance_sq([2, -5, 2], [2, 5, 2], box)[0]
    assert math.isclose(d2, 2.0)
    # zero-length segment = point distance
    assert segment_box_distance_sq([3, 0.5, 0.5], [3, 0.5, 0.5], box)[0] == 4
    # minimum strictly inside the segment and not at a breakpoint
    d2 = segment_box_distance_sq([3, -3, 0.5], [3, 5, 0.5], box)[0]
    assert math.isclose(d2, 4.0)


def test_capsule_hits_matches_distance_and_prefilter_is_exact():
    rng = np.random.default_rng(0)
    lo = rng.uniform(-20, 20, (400, 3))
    boxes = np.stack([lo, lo + rng.uniform(0.2, 3, (400, 3))], axis=1)
    for _ in range(400):
        p0 = rng.uniform(-25, 25, 3)
        p1 = p0 + rng.normal(0, 5, 3)
        r = rng.uniform(0, 3)
        d2 = segment_box_distance_sq(p0, p1, boxes)
        assert capsule_hits(p0, p1, r, boxes) == bool(d2.min() <= r * r)
        cand = set(capsule_aabb_candidates(p0, p1, r, boxes).tolist())
        assert set(np.flatnonzero(d2 <= r * r).tolist()) <= cand
    assert not capsule_hits([0, 0, 0], [1, 1, 1], 1.0, np.zeros((0, 2, 3)))


def test_clearance_is_the_distance_to_the_nearest_box():
    boxes = np.array([[[0.0, 0, 0], [1, 1, 1]], [[5.0, 0, 0], [6, 1, 1]]])
    assert clearance_m([0.5, 0.5, 0.5], boxes) == 0.0
    assert clearance_m([3.0, 0.5, 0.5], boxes) == 2.0
    assert clearance_m([3.0, 0.5, 4.0], boxes) == math.sqrt(4 + 9)
    assert clearance_m([3.0, 0.5, 0.5], boxes, max_range_m=1.5) == math.inf
    assert clearance_m([3.0, 0.5, 0.5], boxes, max_range_m=2.0) == 2.0
    assert clearance_m([3.0, 0, 0], np.zeros((0, 2, 3))) == math.inf
    rng = np.random.default_rng(1)
    for p in rng.uniform(-3, 9, (100, 3)):
        want = min(math.dist(p, np.clip(p, b[0], b[1])) for b in boxes)
        assert math.isclose(math.sqrt(point_box_distance_sq(p, boxes).min()), want,
                            abs_tol=1e-12)


def test_nearest_lattice_point_enumerates_correctly():
    rng = np.random.default_rng(2)
    r = 0.5
    lo = np.round(rng.uniform(-10, 10, (30, 3)) / r) * r
    boxes = np.stack([lo, lo + r * rng.integers(1, 5, (30, 3))], axis=1)
    # all fine-cell centres of all boxes, by enumeration
    centres = []
    for b in boxes:
        n = np.rint((b[1] - b[0]) / r).astype(int)
        g = np.stack(np.meshgrid(*[np.arange(k) for k in n], indexing="ij"), -1).reshape(-1, 3)
        centres.append(b[0] + (g + 0.5) * r)
    centres = np.concatenate(centres)
    for p in rng.uniform(-15, 15, (200, 3)):
        got = nearest_lattice_point(p, boxes, r)
        want = np.min(np.linalg.norm(centres - p, axis=1))
        assert math.isclose(np.linalg.norm(got - p), want, abs_tol=1e-12)
        assert np.min(np.linalg.norm(centres - got, axis=1)) < 1e-12  # it is a centre
    d2, c = lattice_distance_sq([0, 0, 0], boxes[:1], r)
    assert d2.shape == (1,) and c.shape == (1, 3)
    assert nearest_lattice_point([0, 0, 0], np.zeros((0, 2, 3)), r) is None
