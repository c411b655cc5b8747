"""Fixtures of the obstacle-map tests."""

from __future__ import annotations

import pytest
from helpers.obstacle_scenes import SCENE, SCENE_BOUNDS, SCENE_RES

from obstacles.decomposition import decompose
from obstacles.fcl_map import FclBoxMap
from obstacles.occupancy import map_from_decomposition


@pytest.fixture(scope="session")
def scene_decomp():
    return decompose(SCENE, SCENE_RES, bounds_m=SCENE_BOUNDS)


@pytest.fixture(scope="session")
def scene_maps(scene_decomp):
    """Every backend (FCL ones with and without the fast path) on the scene."""
    return {
        "brute_force": map_from_decomposition(scene_decomp, "brute_force"),
        "fcl_octree": map_from_decomposition(scene_decomp, "fcl_octree"),
        "fcl_boxes": map_from_decomposition(scene_decomp, "fcl_boxes"),
        "fcl_octree_exact_only": map_from_decomposition(scene_decomp, "fcl_octree",
                                                        fast_path=False),
        "fcl_boxes_exact_only": map_from_decomposition(scene_decomp, "fcl_boxes",
                                                       fast_path=False),
        "fcl_boxes_cells": FclBoxMap(scene_decomp, merge_cells=False),
    }
