"""The map protocol, the factory, and the fast path's promise (never optimistic)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from helpers.obstacle_scenes import SCENE, random_points

from companion.mission.model import BoxSpec, MapSpec, SphereSpec
from obstacles.box_index import FreeCellIndex
from obstacles.brute_force import BruteForceMap, capsule_hits, nearest_lattice_point
from obstacles.clearance_bound import ClearanceBound
from obstacles.decomposition import decompose
from obstacles.fcl_map import FclBoxMap, FclOcTreeMap
from obstacles.occupancy import (
    AUTO_BACKEND,
    BACKENDS,
    OccupancyMap,
    build_map,
    map_from_spec,
)
from obstacles.octomap_file import write_bt


@pytest.mark.parametrize("backend", ["auto", *BACKENDS])
def test_build_map_gives_a_protocol_map(backend):
    m = build_map(SCENE[:3], 1.0, bounds_m=[[-30, -30, -5], [30, 30, 30]], backend=backend)
    assert isinstance(m, OccupancyMap)
    assert m.name == (AUTO_BACKEND if backend == "auto" else backend)
    assert m.occupied_boxes.shape == (m.n_occupied, 2, 3) and m.n_occupied > 100
    assert m.bounds_m.shape == (2, 3) and m.resolution_m == 1.0
    assert m.sweep_hits([0, 0, 10], [0, 0, 10.1], 0.5)
    assert not m.sweep_hits([-29, -29, 28], [-28, -29, 28], 0.5)
    assert m.clearance_m([0, 0, 10]) == 0.0
    c = m.nearest_free_cell([0, 0, 10])
    assert c is not None and not m.sweep_hits(c, c, 0.0)


def test_auto_backend_is_an_fcl_one_and_unknown_is_refused():
    assert AUTO_BACKEND in ("fcl_octree", "fcl_boxes")
    with pytest.raises(ValueError, match="backend"):
        build_map(SCENE[:1], 1.0, backend="kdtree")


def test_mission_specs_pass_straight_through(tmp_path: Path):
    """The companion hands its dataclasses over as they are (duck typing)."""
    obstacles = [SphereSpec(np.array([0.0, 0, 10]), 3.0),
                 BoxSpec(np.array([10.0, 0, 5]), np.array([2.0, 2, 10]))]
    extra = decompose([SphereSpec(np.array([-10.0, 0, 5]), 1.0)], 0.5,
                      bounds_m=[[-20, -20, -5], [20, 20, 20]])
    bt = write_bt(extra, tmp_path / "city.bt")
    spec = MapSpec(resolution_m=0.5, bounds_m=np.array([[-20.0, -20, -5], [20, 20, 20]]),
                   file=bt)
    m = map_from_spec(obstacles, spec)
    assert m.sweep_hits([0, 0, 10], [0, 0, 10], 0.0)
    assert m.sweep_hits([10, 0, 5], [10, 0, 5], 0.0)
    assert m.sweep_hits([-10, 0, 5], [-10, 0, 5], 0.0)  # from the file
    assert not m.sweep_hits([0, 15, 5], [5, 15, 5], 1.0)
    d = MapSpec()
    assert build_map(obstacles, d.resolution_m, d.bounds_m).bounds_m[0][0] <= -50


def test_clearance_bound_is_never_optimistic(scene_decomp):
    occ = scene_decomp.occupied_boxes_m
    for cell in (None, 0.7, 3.0):
        b = ClearanceBound(occ, scene_decomp.bounds_m, cell_m=cell)
        rng = np.random.default_rng(20)
        pts = random_points(rng, scene_decomp.bounds_m + np.array([[-5, -5, -5], [5, 5, 5]]), 400)
        ref = BruteForceMap(scene_decomp)
        useful = 0
        for p in pts:
            lb = b.lower_bound_m(*p.tolist())
            assert lb <= ref.clearance_m(p) + 1e-12
            useful += lb > 0
        assert useful > 50
        # capsules it clears are clear
        cleared = 0
        for p in pts:
            q = p + rng.normal(0, 2, 3)
            r = float(rng.uniform(0, 2))
            if b.capsule_is_clear(*p.tolist(), *q.tolist(), r):
                cleared += 1
                assert not capsule_hits(p, q, r, occ)
        assert cleared > 20


def test_clearance_bound_on_an_empty_map():
    b = ClearanceBound(np.zeros((0, 2, 3)), np.array([[0, 0, 0], [1, 1, 1.0]]))
    assert b.lower_bound_m(0.5, 0.5, 0.5) == math.inf
    assert b.capsule_is_clear(0, 0, 0, 1, 1, 1, 5.0)


def test_fast_path_answers_most_far_steps_without_fcl(scene_decomp):
    m = FclOcTreeMap(scene_decomp)
    rng = np.random.default_rng(21)
    far = np.array([-30.0, -28.0, 27.0])  # a corner of the workspace, far from shapes
    for _ in range(100):
        p0 = far + rng.uniform(-1, 1, 3)
        assert not m.sweep_hits(p0, p0 + rng.normal(0, 1, 3), 1.5)
    assert m.fcl_calls == 0
    assert m.sweep_hits([0, 0, 10], [0, 0, 11], 0.1)
    assert m.fcl_calls == 1


def test_free_cell_index_with_trees_and_scanned_classes():
    # size classes with many boxes (KD trees) and with few (numpy scan), overlapping
    rng = np.random.default_rng(22)
    r = 1.0
    lo = np.round(rng.uniform(-200, 200, (3000, 3)))
    ext = 2.0 ** rng.choice([0, 1, 2, 5, 7], p=[0.5, 0.3, 0.17, 0.02, 0.01],
                            size=(3000, 1)) * np.ones((1, 3))
    boxes = np.stack([lo, lo + ext], axis=1)
    free = FreeCellIndex(boxes, r)
    assert len(free) == 3000
    assert free._trees and len(free._scan)  # both paths are exercised
    for p in rng.uniform(-250, 250, (200, 3)):
        want = nearest_lattice_point(p, boxes, r)
        got = free.nearest(p)
        assert np.linalg.norm(got - p) == pytest.approx(np.linalg.norm(want - p), abs=1e-9)
    assert FreeCellIndex(np.zeros((0, 2, 3)), r).nearest([0, 0, 0]) is None


@pytest.mark.parametrize("cls", [FclOcTreeMap, FclBoxMap])
def test_fully_occupied_workspace_has_no_free_cell(cls):
    d = decompose([SphereSpec(np.zeros(3), 100.0)], 1.0, bounds_m=[[0, 0, 0], [8, 8, 8]])
    assert d.n_free == 0 and d.n_occupied == 1  # merged into one OctoMap node
    m = cls(d)
    assert m.nearest_free_cell([0, 0, 0]) is None
    assert m.clearance_m([0.3, 0.2, 0.1]) == 0.0
    assert m.clearance_m([10.0, 4.0, 4.0]) == pytest.approx(2.0)
    # across OctoMap's centre planes the same box needs 8 nodes
    assert decompose([SphereSpec(np.zeros(3), 100.0)], 1.0,
                     bounds_m=[[-4, -4, -4], [4, 4, 4]]).n_occupied == 8


@pytest.mark.parametrize("backend", BACKENDS)
def test_non_finite_input_is_never_free(backend):
    m = build_map(SCENE[:1], 1.0, bounds_m=[[-30, -30, -5], [30, 30, 30]], backend=backend)
    nan = [0.0, math.nan, 1.0]
    assert m.sweep_hits(nan, [1, 1, 1], 0.5)
    assert m.sweep_hits([1, 1, 1], [1, 1, math.inf], 0.5)
    assert m.sweep_hits([20, 20, 20], [21, 20, 20], math.nan)
    assert m.clearance_m(nan) == 0.0
    assert m.nearest_free_cell(nan) is None
