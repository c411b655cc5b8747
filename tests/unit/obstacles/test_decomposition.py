"""Cell decomposition: the cells tile the workspace exactly once, conservatively (§4.2)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.obstacle_scenes import (
    SCENE,
    SCENE_BOUNDS,
    SCENE_RES,
    cells_containing,
    in_closed_boxes,
    random_points,
)

from obstacles.decomposition import KEY_ORIGIN, decompose
from obstacles.primitives import Box, Cylinder, Sphere


def _volume(boxes):
    return float(np.sum(np.prod(boxes[:, 1] - boxes[:, 0], axis=1)))


def test_cells_tile_the_workspace_exactly_once(scene_decomp):
    d = scene_decomp
    b = d.bounds_m
    occ, free = d.occupied_boxes_m, d.free_boxes_m
    cells = np.concatenate([occ, free])
    # every cell has positive volume and lies in the workspace
    assert np.all(cells[:, 1] > cells[:, 0])
    assert np.all(cells[:, 0] >= b[0] - 1e-9) and np.all(cells[:, 1] <= b[1] + 1e-9)
    # volumes add up to the workspace ...
    assert _volume(cells) == pytest.approx(float(np.prod(b[1] - b[0])), rel=1e-12)
    # ... and each random point is in exactly one cell (no overlap, no gap)
    pts = random_points(np.random.default_rng(0), b, 3000)
    assert np.all(cells_containing(pts, cells) == 1)
    # also at cell corners and face centres of random cells (the hard places)
    rng = np.random.default_rng(1)
    pick = cells[rng.integers(len(cells), size=300)]
    corners = pick[:, 0]
    face = pick[:, 0] + 0.5 * (pick[:, 1] - pick[:, 0]) * np.array([0, 1, 1])
    n = cells_containing(np.concatenate([corners, face]), cells)
    assert np.all(n == 1)


def test_workspace_is_the_bounds_snapped_outward(scene_decomp):
    b = scene_decomp.bounds_m
    assert np.all(b[0] <= SCENE_BOUNDS[0]) and np.all(b[1] >= SCENE_BOUNDS[1])
    assert np.all(SCENE_BOUNDS[0] - b[0] < SCENE_RES) and np.all(b[1] - SCENE_BOUNDS[1] < SCENE_RES)
    # on the OctoMap key grid
    k = b / SCENE_RES
    assert np.allclose(k, np.round(k), atol=1e-9)


def test_every_point_inside_an_obstacle_is_in_an_occupied_cell(scene_decomp):
    rng = np.random.default_rng(2)
    occ = scene_decomp.occupied_boxes_m
    for shape in SCENE:
        lo, hi = shape.aabb_m
        pts = rng.uniform(lo, hi, size=(2500, 3))
        inside = np.array([shape.contains(p) for p in pts])
        pts = pts[inside]
        # surface points too: closed obstacles
        assert len(pts) > 100
        assert np.all(in_closed_boxes(pts, occ))
        assert np.all(scene_decomp.occupied_at(pts))


def _meets_any(boxes, shapes, tol=1e-9):
    """Independent closed test of each box against every shape."""
    hit = np.zeros(len(boxes), bool)
    lo, hi = boxes[:, 0], boxes[:, 1]
    for s in shapes:
        if isinstance(s, Sphere):
            q = np.clip(s.center_m, lo, hi) - s.center_m
            hit |= np.sum(q * q, axis=1) <= (s.radius_m + tol) ** 2
        elif isinstance(s, Box):
            a = s.aabb_m
            hit |= np.all((lo <= a[1] + tol) & (a[0] - tol <= hi), axis=1)
        else:
            zc, hz = s.center_m[2], 0.5 * s.height_m
            zok = (lo[:, 2] <= zc + hz + tol) & (hi[:, 2] >= zc - hz - tol)
            q = np.clip(s.center_m[:2], lo[:, :2], hi[:, :2]) - s.center_m[:2]
            hit |= zok & (np.sum(q * q, axis=1) <= (s.radius_m + tol) ** 2)
    return hit


def test_free_cells_meet_no_obstacle_and_fine_occupied_cells_meet_one(scene_decomp):
    d = scene_decomp
    assert not np.any(_meets_any(d.free_boxes_m, SCENE))
    fine = d.occupied_boxes_m[d.occupied_level == 0]
    assert len(fine) > 1000
    assert np.all(_meets_any(fine, SCENE))  # conservative, but not more than the rule
    # merged occupied cells are made of fine cells that all meet an obstacle
    big = d.occupied_boxes_m[d.occupied_level >= 1]
    assert len(big) > 10
    r = d.resolution_m
    for box in big[:50]:
        n = np.rint((box[1] - box[0]) / r).astype(int)
        g = np.stack(np.meshgrid(*[np.arange(k) for k in n], indexing="ij"), -1).reshape(-1, 3)
        sub = np.stack([box[0] + g * r, box[0] + (g + 1) * r], axis=1)
        assert np.all(_meets_any(sub, SCENE))


def test_cells_are_merged_where_homogeneous(scene_decomp):
    d = scene_decomp
    assert d.n_occupied < d.n_occupied_fine / 2
    # free cells are big away from obstacles: far fewer cells than fine cells
    fine_total = np.prod(np.rint((d.bounds_m[1] - d.bounds_m[0]) / d.resolution_m))
    assert d.n_free < fine_total / 50
    # no 8 occupied siblings are left unmerged
    for level in range(0, 15):
        lo = d.occupied_key_lo[d.occupied_level == level]
        if len(lo):
            parent = lo >> (level + 1)
            _, counts = np.unique(parent, axis=0, return_counts=True)
            assert counts.max() < 8


def test_occupied_cells_are_octomap_nodes_inside_the_workspace(scene_decomp):
    d = scene_decomp
    size = np.int64(1) << d.occupied_level
    assert np.all(d.occupied_key_lo % size[:, None] == 0)
    assert np.all(d.occupied_key_lo >= d.workspace_key_lo)
    assert np.all(d.occupied_key_lo + size[:, None] <= d.workspace_key_hi)


def test_merged_boxes_have_the_same_union(scene_decomp):
    d = scene_decomp
    merged = d.merged_occupied_boxes_m
    assert len(merged) < d.n_occupied / 3
    assert _volume(merged) == pytest.approx(_volume(d.occupied_boxes_m), rel=1e-12)
    rng = np.random.default_rng(5)
    pts = random_points(rng, d.bounds_m, 3000)
    # disjoint (each point in at most one) and the same set as the cells
    n = cells_containing(pts, merged)
    assert n.max() == 1
    assert np.array_equal(n == 1, d.occupied_at(pts))


def test_grid_aligned_box_occupies_its_cells_and_the_touching_ones():
    # the closed-set rule: a box whose faces are on cell faces also claims the
    # neighbours it touches (conservative)
    d = decompose([Box([0.5, 0.5, 0.5], [1, 1, 1])], 1.0, bounds_m=[[-4, -4, -4], [4, 4, 4]])
    assert d.n_occupied_fine == 27
    b = d.occupied_boxes_m
    assert np.allclose(b[:, 0].min(0), -1) and np.allclose(b[:, 1].max(0), 2)


def test_default_bounds_are_the_objects_plus_50_m():
    d = decompose([Sphere([10, 0, 0], 1), Box([-5, 0, 3], [2, 2, 2])], 1.0)
    assert np.allclose(d.bounds_m, [[-56, -51, -51], [61, 51, 54]])


def test_no_obstacles_gives_one_free_workspace():
    d = decompose([], 1.0, bounds_m=[[0, 0, 0], [10, 10, 10]])
    assert d.n_occupied == 0
    assert _volume(d.free_boxes_m) == pytest.approx(1000)
    with pytest.raises(ValueError, match="bounds"):
        decompose([], 1.0)


def test_bad_bounds_and_resolution_are_refused():
    s = [Sphere([0, 0, 0], 1)]
    with pytest.raises(ValueError):
        decompose(s, 1.0, bounds_m=[[0, 0, 0], [0, 1, 1]])
    with pytest.raises(ValueError):
        decompose(s, 0.0)
    with pytest.raises(ValueError, match="OctoMap"):
        decompose(s, 0.01, bounds_m=[[-400, -1, -1], [1, 1, 1]])


def test_obstacles_outside_explicit_bounds_are_clipped():
    d = decompose([Sphere([0, 0, 0], 5)], 1.0, bounds_m=[[2, -10, -10], [10, 10, 10]])
    assert np.all(d.occupied_boxes_m[:, 0, 0] >= 2)
    assert d.n_occupied > 0


def test_occupied_at_matches_the_boxes(scene_decomp):
    pts = random_points(np.random.default_rng(3), scene_decomp.bounds_m, 3000)
    got = scene_decomp.occupied_at(pts)
    want = cells_containing(pts, scene_decomp.occupied_boxes_m) == 1
    assert np.array_equal(got, want)
    assert got.sum() > 50
    outside = np.array([[1e3, 0, 0], [0, -1e3, 0]])
    assert not np.any(scene_decomp.occupied_at(outside))


def test_many_fine_cells_build_and_stay_occupied():
    # the build time is measured by benchmarks/bench_obstacles.py, not asserted here
    # ~2e5 occupied fine cells at the boundaries of a few hundred shapes
    rng = np.random.default_rng(4)
    shapes = []
    for _ in range(150):
        c = rng.uniform([0, 0, 0], [400, 400, 60])
        k = rng.integers(3)
        if k == 0:
            shapes.append(Sphere(c, rng.uniform(2, 9)))
        elif k == 1:
            shapes.append(Box(c, rng.uniform(3, 20, 3)))
        else:
            shapes.append(Cylinder(c, rng.uniform(1, 6), rng.uniform(5, 40)))
    d = decompose(shapes, 0.5, bounds_m=[[-20, -20, -20], [420, 420, 90]])
    assert d.n_occupied > 1e5
    # spot check: points inside shapes are occupied
    for s in shapes[:20]:
        lo, hi = s.aabb_m
        p = rng.uniform(lo, hi, (200, 3))
        p = p[[s.contains(q) for q in p]]
        assert np.all(d.occupied_at(p))


def test_key_grid_matches_octomap():
    import octomap

    # (not on cell faces: OctoMap converts coordinates to float32 first)
    t = octomap.OcTree(0.3)
    for p in ([0.01, 0.01, 0.01], [-0.01, 5.2, -7.9], [123.4, -0.31, 0.31]):
        k = t.coordToKey(np.array(p))
        ours = np.floor(np.array(p) / 0.3).astype(int) + KEY_ORIGIN
        assert [k[0], k[1], k[2]] == ours.tolist()
