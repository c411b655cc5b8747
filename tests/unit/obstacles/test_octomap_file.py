"""OctoMap ``.bt`` files: what we write is what OctoMap writes; ``map.file`` loads back."""

from __future__ import annotations

import fcl
import numpy as np
import octomap
import pytest

from obstacles.decomposition import decompose
from obstacles.octomap_file import (
    bt_bytes,
    bt_data,
    fcl_octree_data,
    read_bt_occupied,
    to_octomap,
    write_bt,
)
from obstacles.primitives import Box, Sphere


def _key_set(boxes, res):
    return set(map(tuple, np.rint(boxes.reshape(-1, 6) / res).astype(np.int64).tolist()))


def test_written_file_is_read_by_octomap_with_the_same_occupied_cells(scene_decomp, tmp_path):
    path = write_bt(scene_decomp, tmp_path / "scene.bt")
    tree = octomap.OcTree(0.1)
    assert tree.readBinary(str(path).encode())
    assert tree.getResolution() == pytest.approx(scene_decomp.resolution_m)
    occ = read_bt_occupied(path)
    assert occ.resolution_m == pytest.approx(scene_decomp.resolution_m)
    r = scene_decomp.resolution_m
    assert _key_set(occ.boxes_m, r) == _key_set(scene_decomp.occupied_boxes_m, r)
    # OctoMap re-serialises the tree to the very same bytes: our stream is canonical
    ours = bt_bytes(scene_decomp)
    theirs = tree.writeBinary()
    assert theirs[theirs.index(b"data\n"):] == ours[ours.index(b"data\n"):]
    assert tree.size() == bt_data(scene_decomp)[1]


def test_bt_round_trip_gives_the_same_occupied_set(scene_decomp, tmp_path):
    path = write_bt(scene_decomp, tmp_path / "scene.bt")
    again = decompose([], scene_decomp.resolution_m, bounds_m=scene_decomp.bounds_m,
                      bt_file=path)
    r = scene_decomp.resolution_m
    assert again.n_occupied == scene_decomp.n_occupied
    assert _key_set(again.occupied_boxes_m, r) == _key_set(scene_decomp.occupied_boxes_m, r)
    assert np.array_equal(again.bounds_m, scene_decomp.bounds_m)


def test_file_made_by_octomap_itself_is_merged_into_the_map(tmp_path):
    t = octomap.OcTree(0.5)
    voxels = np.array([[10.25, 0.25, 3.25], [10.75, 0.25, 3.25], [-4.75, 2.25, 0.75]])
    for v in voxels:
        t.updateNode(v, True)
    t.updateNode(np.array([0.25, 0.25, 0.25]), False)  # free: ignored
    t.updateInnerOccupancy()
    path = tmp_path / "octomap.bt"
    assert t.writeBinary(str(path).encode())
    d = decompose([Sphere([0, 30, 5], 2)], 0.5, bt_file=path)
    occ = d.occupied_boxes_m
    for v in voxels:
        assert d.occupied_at(v[None])[0]
        # exactly the voxel, no dilation: the neighbours are free
        assert not d.occupied_at((v + np.array([0, 0, 0.5]))[None])[0]
    assert not d.occupied_at(np.array([[0.25, 0.25, 0.25]]))[0]
    # default bounds include the file's voxels
    assert np.allclose(d.bounds_m, [[-55, -50, -49.5], [61, 82, 57]])
    assert len(occ) >= 4


def test_file_at_another_resolution(tmp_path):
    coarse = decompose([Box([3.0, 3.0, 3.0], [1.5, 1.5, 1.5])], 2.0,
                       bounds_m=[[-10, -10, -10], [10, 10, 10]])
    path = write_bt(coarse, tmp_path / "coarse.bt")
    # finer map: a 2 m voxel becomes its eight 1 m cells, nothing more
    fine = decompose([], 1.0, bounds_m=[[-10, -10, -10], [10, 10, 10]], bt_file=path)
    assert fine.n_occupied_fine == 8 * coarse.n_occupied_fine
    # coarser map (4 m) than a 0.3 m file: every cell the voxels overlap, a superset
    small = decompose([Sphere([1.0, 1.0, 1.0], 0.4)], 0.3, bounds_m=[[-5, -5, -5], [5, 5, 5]])
    p = write_bt(small, tmp_path / "small.bt")
    big = decompose([], 4.0, bounds_m=[[-8, -8, -8], [8, 8, 8]], bt_file=p)
    c = 0.5 * (small.occupied_boxes_m[:, 0] + small.occupied_boxes_m[:, 1])
    assert np.all(big.occupied_at(c))
    assert big.n_occupied_fine <= 8


def test_voxels_outside_explicit_bounds_are_dropped(scene_decomp, tmp_path):
    path = write_bt(scene_decomp, tmp_path / "scene.bt")
    d = decompose([], scene_decomp.resolution_m, bounds_m=[[0, 0, 0], [10, 10, 10]],
                  bt_file=path)
    assert d.n_occupied > 0
    assert np.all(d.occupied_boxes_m[:, 0] >= d.bounds_m[0] - 1e-9)
    assert np.all(d.occupied_boxes_m[:, 1] <= d.bounds_m[1] + 1e-9)


def test_empty_map_file(tmp_path):
    d = decompose([], 1.0, bounds_m=[[0, 0, 0], [4, 4, 4]])
    path = write_bt(d, tmp_path / "empty.bt")
    assert bt_data(d) == (b"", 0)
    t = octomap.OcTree(1.0)
    assert t.readBinary(str(path).encode()) and t.size() == 0
    assert read_bt_occupied(path).boxes_m.shape == (0, 2, 3)
    assert to_octomap(d).size() == 0


def test_bad_files_are_refused(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_bt_occupied(tmp_path / "missing.bt")
    p = tmp_path / "text.bt"
    p.write_text("not an octomap\n")
    with pytest.raises(ValueError, match="OctoMap"):
        read_bt_occupied(p)


def test_to_octomap_tree_has_the_cells(scene_decomp):
    t = to_octomap(scene_decomp)
    occ = scene_decomp.occupied_boxes_m
    centres = 0.5 * (occ[:, 0] + occ[:, 1])
    for c in centres[:: max(1, len(centres) // 200)]:
        node = t.search(c)
        assert t.isNodeOccupied(node)


def test_python_fcl_wants_signed_bytes(scene_decomp):
    """The python-fcl quirk documented in octomap_file: bytes overflow, signed ints work."""
    raw, _ = bt_data(scene_decomp)
    assert max(raw) >= 128  # the stream has such bytes (0xaa = occupied leaves)
    with pytest.raises(OverflowError):
        fcl.OcTree(scene_decomp.resolution_m, raw)
    data = fcl_octree_data(scene_decomp)
    assert min(data) < 0 and max(data) < 128
    fcl.OcTree(scene_decomp.resolution_m, data)
