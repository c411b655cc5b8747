"""The step guard of §4.2 / eq 27 (docs/spec/guidance-math.md §13): every backend against brute
force.

The obstacle step must never send a step whose swept volume touches an occupied cell,
so the important number is the count of false negatives (guard says free, brute force
says hit): it must be zero, for both FCL structures, with and without the fast path.
False positives are allowed only within the documented slack (``FCL_SLACK_M``).
"""

from __future__ import annotations

import math

import fcl
import numpy as np
import pytest
from helpers.obstacle_scenes import cells_containing, random_points
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from obstacles.brute_force import capsule_aabb_candidates, segment_box_distance_sq
from obstacles.decomposition import decompose
from obstacles.fcl_map import FCL_SLACK_M, FclBoxMap, FclOcTreeMap, segment_quaternion
from obstacles.primitives import Box, Cylinder, Sphere

GUARDS = ("fcl_octree", "fcl_boxes", "fcl_octree_exact_only", "fcl_boxes_exact_only",
          "fcl_boxes_cells")


def _segments(rng, bounds, n):
    """Steps like a guidance loop's (short), fast vehicles' (long) and near-zero ones."""
    p0 = random_points(rng, bounds, n)
    scale = rng.choice([0.05, 2.0, 10.0, 50.0], size=n)
    p1 = p0 + rng.normal(size=(n, 3)) * scale[:, None]
    r = rng.choice([0.0, 0.3, 1.5, 3.0], size=n) * rng.uniform(0.5, 1.0, size=n)
    return p0, p1, r


def test_guard_has_no_false_negatives_on_random_segments(scene_maps):
    rng = np.random.default_rng(10)
    occ = scene_maps["brute_force"].occupied_boxes
    p0s, p1s, rs = _segments(rng, scene_maps["brute_force"].bounds_m, 2000)
    n_hit = 0
    fp = {g: 0 for g in GUARDS}
    for p0, p1, r in zip(p0s, p1s, rs, strict=True):
        # exact distance over the boxes that can be within r + 1 mm (exact prefilter)
        near = occ[capsule_aabb_candidates(p0, p1, r + 1e-3, occ)]
        d = math.sqrt(segment_box_distance_sq(p0, p1, near).min()) if len(near) else math.inf
        truth = d <= r
        assert scene_maps["brute_force"].sweep_hits(p0, p1, r) == truth
        n_hit += truth
        for g in GUARDS:
            got = scene_maps[g].sweep_hits(p0, p1, r)
            if truth:
                assert got, (g, p0.tolist(), p1.tolist(), r, d)
            elif got:
                fp[g] += 1
                assert d <= r + 2 * FCL_SLACK_M, (g, p0.tolist(), p1.tolist(), r, d)
    # the sample must exercise both answers
    assert 200 < n_hit < 1800
    assert max(fp.values()) <= 3, fp


def _grazing_cases(rng, n):
    """Segments passing a face, an edge or a corner of the unit cell at r +- eps."""
    out = []
    for _ in range(n):
        r = float(rng.choice([0.1, 0.5, 1.5]))
        eps = float(rng.choice([-1e-5, -1e-7, 1e-7, 1e-5]))
        length = float(rng.choice([0.5, 3.0, 50.0]))
        kind = int(rng.integers(3))
        if kind == 0:  # over the top face, horizontal
            c = np.array([rng.uniform(0, 1), rng.uniform(0, 1), 1 + r + eps])
            u = np.array([*rng.normal(size=2), 0.0])
        elif kind == 1:  # along the edge x = 1, z = 1
            c = np.array([1, rng.uniform(0, 1), 1]) + (r + eps) * np.array([1, 0, 1]) / 2**0.5
            u = np.array([0.0, 1.0, 0.0])
        else:  # past the corner (1, 1, 1)
            v = np.ones(3) / 3**0.5
            c = np.ones(3) + (r + eps) * v
            u = np.cross(v, rng.normal(size=3))
        u /= np.linalg.norm(u)
        p0 = c - rng.uniform(0.1, 0.9) * length * u
        out.append((p0, p0 + length * u, r))
    return out


@pytest.mark.parametrize("cls", [FclOcTreeMap, FclBoxMap])
@pytest.mark.parametrize("fast", [True, False])
def test_guard_on_grazing_contacts(cls, fast):
    d = decompose([Box([0.5, 0.5, 0.5], [0.999, 0.999, 0.999])], 1.0,
                  bounds_m=[[-60, -60, -60], [60, 60, 60]])
    assert d.n_occupied_fine == 1
    m = cls(d, fast_path=fast)
    occ = d.occupied_boxes_m
    for p0, p1, r in _grazing_cases(np.random.default_rng(11), 600):
        dist = math.sqrt(segment_box_distance_sq(p0, p1, occ).min())
        got = m.sweep_hits(p0, p1, r)
        if dist <= r:
            assert got, (p0, p1, r, dist)
        elif dist > r + 2 * FCL_SLACK_M:
            assert not got, (p0, p1, r, dist)


@pytest.mark.parametrize("name", GUARDS)
def test_fast_vehicle_never_tunnels_through_a_one_cell_wall(name, scene_maps):
    """50 m steps through the 0.3 m wall at y = 20 (one cell thick in the map)."""
    m = scene_maps[name]
    rng = np.random.default_rng(12)
    for _ in range(300):
        x, z = rng.uniform(-14, 14), rng.uniform(1, 19)
        cross = np.array([x, 20.0 + rng.uniform(-0.3, 0.3), z])  # a point of the wall
        u = rng.normal(size=3)
        u[1] = abs(u[1]) + 0.2  # crossing the wall's plane
        u /= np.linalg.norm(u)
        s = rng.uniform(0.05, 0.95)
        p0, p1 = cross - s * 50 * u, cross + (1 - s) * 50 * u
        assert m.sweep_hits(p0, p1, 0.0)
        assert m.sweep_hits(p0, p1, 0.5)
        # the end points alone may well be free: that is the tunnelling case
    p0, p1 = np.array([10.0, 2.0, 10.0]), np.array([10.0, 60.0, 10.0])
    assert m.sweep_hits(p0, p1, 0.0)
    assert m.clearance_m(p0) > 1 and m.clearance_m(p1) > 1  # both ends far from it


@pytest.mark.parametrize("name", GUARDS)
def test_clearance_agrees_with_brute_force(name, scene_maps):
    ref, m = scene_maps["brute_force"], scene_maps[name]
    rng = np.random.default_rng(13)
    pts = random_points(rng, ref.bounds_m + np.array([[-10, -10, -10], [10, 10, 10]]), 250)
    n_zero = 0
    for p in pts:
        for max_range in (math.inf, 4.0):
            want = ref.clearance_m(p, max_range)
            got = m.clearance_m(p, max_range)
            if want == math.inf:
                assert got == math.inf
            else:
                assert got == pytest.approx(want, abs=1e-9)
            n_zero += want == 0
    assert n_zero > 3


def test_fcl_octree_distance_agrees_with_brute_force(scene_maps):
    """FCL's own octree distance (not used for clearance_m: slow) is exact."""
    ref, m = scene_maps["brute_force"], scene_maps["fcl_octree"]
    rng = np.random.default_rng(16)
    for p in random_points(rng, ref.bounds_m, 60):
        assert m.fcl_distance_m(p) == pytest.approx(ref.clearance_m(p), abs=1e-9)


@pytest.mark.parametrize("name", ["fcl_octree", "fcl_boxes", "fcl_boxes_cells"])
def test_nearest_free_cell_agrees_with_brute_force(name, scene_maps, scene_decomp):
    ref, m = scene_maps["brute_force"], scene_maps[name]
    rng = np.random.default_rng(14)
    occ = scene_decomp.occupied_boxes_m
    # points in occupied cells (the case the obstacle step asks about) and anywhere
    inside = occ[rng.integers(len(occ), size=150)]
    pts = np.concatenate([rng.uniform(inside[:, 0], inside[:, 1]),
                          random_points(rng, ref.bounds_m, 100)])
    r = scene_decomp.resolution_m
    for p in pts:
        want, got = ref.nearest_free_cell(p), m.nearest_free_cell(p)
        assert np.linalg.norm(got - p) == pytest.approx(np.linalg.norm(want - p), abs=1e-9)
        assert not scene_decomp.occupied_at(got[None])[0]
        k = (got - scene_decomp.bounds_m[0]) / r - 0.5  # a fine-cell centre
        assert np.allclose(k, np.round(k), atol=1e-6)


@pytest.mark.parametrize("cls", [FclOcTreeMap, FclBoxMap])
def test_degenerate_inputs(cls):
    d = decompose([Box([0.5, 0.5, 0.5], [1, 1, 1])], 1.0, bounds_m=[[-5, -5, -5], [5, 5, 5]])
    m = cls(d)
    assert m.sweep_hits([0.5, 0.5, 0.5], [0.5, 0.5, 0.5], 0.0)  # zero length, inside
    assert m.sweep_hits([3.4, 0.5, 0.5], [3.4, 0.5, 0.5], 1.5)  # zero length, touching
    assert not m.sweep_hits([3.6, 0.5, 0.5], [3.6, 0.5, 0.5], 1.5)
    assert m.sweep_hits([0, 0, math.nan], [1, 1, 1], 0.5)  # never send a NaN step
    assert m.sweep_hits([4, 4, 4], [4, 4, 4.1], -1.0)
    assert m.sweep_hits([0.5, 0.5, 8.0], [0.5, 0.5, -8.0], 0.0)  # straight down (u = -z)
    assert m.sweep_hits((0.5, 0.5, -8.0), (0.5, 0.5, 8.0), 0.0)  # up; tuples accepted
    empty = cls(decompose([], 1.0, bounds_m=[[0, 0, 0], [4, 4, 4]]))
    assert not empty.sweep_hits([0, 0, 0], [4, 4, 4], 10.0)
    assert empty.clearance_m([1, 1, 1]) == math.inf
    assert np.allclose(empty.nearest_free_cell([1.2, 1.2, 1.2]), [1.5, 1.5, 1.5])


def test_segment_quaternion_turns_z_onto_the_segment():
    rng = np.random.default_rng(15)
    dirs = [*rng.normal(size=(50, 3)), np.array([0, 0, -1.0]), np.array([0, 0, 1.0]),
            np.array([1e-9, 0, -1.0])]
    for d in dirs:
        length = float(np.linalg.norm(d))
        q = segment_quaternion(*d, length)
        assert math.isclose(np.linalg.norm(q), 1.0)
        R = fcl.Transform(np.array(q), np.zeros(3)).getRotation()
        assert np.allclose(R @ [0, 0, 1], d / length, atol=1e-9)


def test_fcl_distance_returns_minus_one_on_overlap():
    """python-fcl quirk relied on (and clamped) by clearance_m."""
    box = fcl.CollisionObject(fcl.Box(1, 1, 1), fcl.Transform())
    pt = fcl.CollisionObject(fcl.Sphere(0.0), fcl.Transform(np.array([0.1, 0, 0])))
    assert fcl.distance(pt, box) == -1.0
    near = fcl.CollisionObject(fcl.Sphere(0.5), fcl.Transform(np.array([0.8, 0, 0])))
    assert fcl.distance(near, box) == -1.0  # within the probe's radius: -1, not -0.2


def test_fcl_naive_continuous_collision_tunnels():
    """Why the guard is a static capsule and not fcl.continuousCollide: the default
    naive CCD samples the motion and misses a thin wall on a long step."""
    wall = fcl.CollisionObject(fcl.Box(0.2, 20, 20), fcl.Transform(np.array([10.0, 0, 0])))
    ball = fcl.CollisionObject(fcl.Sphere(0.5), fcl.Transform(np.zeros(3)))
    req = fcl.ContinuousCollisionRequest(ccd_solver_type=fcl.CCDSolverType.CCDC_NAIVE)
    res = fcl.ContinuousCollisionResult()
    fcl.continuousCollide(ball, fcl.Transform(np.array([50.0, 0, 0])), wall,
                          fcl.Transform(np.array([10.0, 0, 0])), req, res)
    assert not res.is_collide  # FCL: "no collision"; the capsule test says hit
    d = decompose([Box([10.0, 0, 0], [0.2, 20, 20])], 0.5, bounds_m=[[-5, -15, -15],
                                                                    [60, 15, 15]])
    assert FclOcTreeMap(d).sweep_hits([0, 0, 0], [50, 0, 0], 0.5)


@st.composite
def _scenes(draw):
    """Random small worlds: a few shapes, a resolution, bounds not on the grid."""
    res = draw(st.sampled_from([0.3, 0.5, 1.0, 1.7]))
    shapes = []
    for _ in range(draw(st.integers(1, 4))):
        c = [draw(st.floats(-8, 8)) for _ in range(3)]
        kind = draw(st.sampled_from(["sphere", "box", "cylinder"]))
        if kind == "sphere":
            shapes.append(Sphere(c, draw(st.floats(0.05, 4))))
        elif kind == "box":
            shapes.append(Box(c, [draw(st.floats(0.05, 6)) for _ in range(3)]))
        else:
            shapes.append(Cylinder(c, draw(st.floats(0.05, 4)), draw(st.floats(0.05, 6))))
    lo = [draw(st.floats(-14, -9)) for _ in range(3)]
    hi = [draw(st.floats(9, 14)) for _ in range(3)]
    return shapes, res, np.array([lo, hi])


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_scenes(), st.integers(0, 2**31))
def test_random_worlds_tile_and_guard(scene, seed):
    shapes, res, bounds = scene
    d = decompose(shapes, res, bounds_m=bounds)
    cells = np.concatenate([d.occupied_boxes_m, d.free_boxes_m])
    ws = d.bounds_m
    assert np.sum(np.prod(cells[:, 1] - cells[:, 0], axis=1)) == pytest.approx(
        float(np.prod(ws[1] - ws[0])), rel=1e-12)
    rng = np.random.default_rng(seed)
    pts = random_points(rng, ws, 300)
    assert np.all(cells_containing(pts, cells) == 1)
    for s in shapes:  # points inside a shape (and the workspace) are in occupied cells
        lo, hi = s.aabb_m
        q = rng.uniform(lo, hi, (60, 3))
        q = q[[s.contains(x) for x in q] & np.all((q >= ws[0]) & (q < ws[1]), axis=1)]
        assert np.all(d.occupied_at(q))
    maps = [FclOcTreeMap(d), FclBoxMap(d)]
    occ = d.occupied_boxes_m
    for _ in range(60):
        p0 = rng.uniform(ws[0], ws[1])
        p1 = p0 + rng.normal(0, rng.choice([1.0, 8.0, 30.0]), 3)
        r = float(rng.uniform(0, 1.5))
        dist = math.sqrt(segment_box_distance_sq(p0, p1, occ).min())
        for m in maps:
            got = m.sweep_hits(p0, p1, r)
            assert got or dist > r
            assert not got or dist <= r + 2 * FCL_SLACK_M
        assert maps[0].clearance_m(p0) == pytest.approx(
            math.sqrt(float(np.min(np.sum(np.maximum(np.maximum(occ[:, 0] - p0, 0),
                                                     p0 - occ[:, 1]) ** 2, axis=1)))),
            abs=1e-9)
