"""The planner's free space is exactly the free fine lattice, and its graph is the
face adjacency (issue 15).

The reference is written here, by brute force: a uniform lattice of spacing
``min_cell`` over the bounds; a lattice cell is free iff the clearance of its centre
(scanning every merged occupied box in numpy, independent of the k-d trees) minus its
half diagonal exceeds ``R + FREE_SLACK_M``. ``tests/unit/obstacles/test_planner.py``
reuses :func:`field_case` (cached) for the search.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np
import pytest
from scipy import ndimage
from scipy.sparse import csgraph

from obstacles.decomposition import CellDecomposition, decompose
from obstacles.free_space import FREE_SLACK_M, FreeSpace
from obstacles.primitives import Box, Cylinder, Sphere

RADIUS_M = 1.5  # vehicle 0.5 m + margin 1 m
RES_M = 1.0
BOUNDS = np.array([[0.0, 0.0, 0.0], [22.0, 16.0, 6.0]])
N_FIELDS = 50


def brute_clearance(points: np.ndarray, boxes: np.ndarray, chunk: int = 2048) -> np.ndarray:
    """Distance from each point to the nearest box, scanning every box."""
    out = np.empty(len(points))
    lo, hi = boxes[None, :, 0], boxes[None, :, 1]
    for s in range(0, len(points), chunk):
        p = points[s:s + chunk, None, :]
        g = np.maximum(np.maximum(lo - p, 0.0), p - hi)
        out[s:s + chunk] = np.sqrt(np.min(np.einsum("ijk,ijk->ij", g, g), axis=1))
    return out


@dataclass
class Lattice:
    """The brute-force reference: free fine cells and their 6-connected components."""

    u: float
    origin: np.ndarray
    free: np.ndarray  # (nx, ny, nz) bool
    labels: np.ndarray  # 0 = not free

    def index(self, p: np.ndarray) -> tuple[np.ndarray, ...]:
        k = np.floor((np.atleast_2d(p) - self.origin) / self.u).astype(np.int64)
        return k[:, 0], k[:, 1], k[:, 2]

    def free_at(self, p: np.ndarray) -> np.ndarray:
        return self.free[self.index(p)]

    def connected(self, a: np.ndarray, b: np.ndarray) -> bool:
        la, lb = self.labels[self.index(a)][0], self.labels[self.index(b)][0]
        return bool(la != 0 and la == lb)

    def centres(self, mask: np.ndarray) -> np.ndarray:
        return self.origin + (np.argwhere(mask) + 0.5) * self.u


def reference_lattice(decomp: CellDecomposition, radius_m: float, u: float) -> Lattice:
    b = decomp.bounds_m
    shape = tuple(round(float(x)) for x in (b[1] - b[0]) / u)
    idx = np.indices(shape).reshape(3, -1).T
    centres = b[0] + (idx + 0.5) * u
    boxes = decomp.merged_occupied_boxes_m
    clear = brute_clearance(centres, boxes) if len(boxes) else np.full(len(centres), math.inf)
    free = (clear - 0.5 * math.sqrt(3.0) * u > radius_m + FREE_SLACK_M).reshape(shape)
    labels, _ = ndimage.label(free)  # 6-connectivity (faces) in 3-D
    return Lattice(u, b[0].copy(), free, labels)


def random_field(seed: int) -> list:
    """Seeded small fields: clutter, walls with gaps (some too narrow), forests."""
    rng = np.random.default_rng(seed)
    kind = seed % 4
    shapes: list = []
    if kind in (1, 3):  # one or two walls across x, each with a gap (full height)
        for x in ([rng.uniform(7, 14)] if kind == 1 else [rng.uniform(5, 8), rng.uniform(13, 16)]):
            gap = rng.uniform(3.0, 8.0)
            y0 = rng.uniform(1.0, 15.0 - gap)
            th = rng.uniform(0.4, 2.0)
            shapes.append(Box([x, y0 / 2, 3.0], [th, y0, 8.0]))
            y1 = y0 + gap
            shapes.append(Box([x, (y1 + 16.0) / 2, 3.0], [th, 16.0 - y1, 8.0]))
    if kind == 2:  # forest
        for _ in range(int(rng.integers(6, 14))):
            shapes.append(Cylinder([rng.uniform(4, 18), rng.uniform(0, 16), 3.0],
                                   rng.uniform(0.3, 1.5), 8.0))
    for _ in range(int(rng.integers(1, 5))):  # clutter everywhere
        c = [rng.uniform(4, 18), rng.uniform(0, 16), rng.uniform(0, 6)]
        if rng.integers(2):
            shapes.append(Sphere(c, rng.uniform(0.5, 2.5)))
        else:
            shapes.append(Box(c, rng.uniform(0.5, 4.0, 3)))
    return shapes


@dataclass
class FieldCase:
    shapes: list
    decomp: CellDecomposition
    ref: Lattice
    free: FreeSpace


@cache
def field_case(seed: int) -> FieldCase:
    shapes = random_field(seed)
    d = decompose(shapes, RES_M, bounds_m=BOUNDS)
    fs = FreeSpace.build(d, RADIUS_M)
    return FieldCase(shapes, d, reference_lattice(d, RADIUS_M, fs.min_cell_m), fs)


def covered_lattice(fs: FreeSpace, ref: Lattice) -> np.ndarray:
    """How many free cells cover each lattice cell."""
    cover = np.zeros(ref.free.shape, np.int64)
    lo = np.rint((fs.lo_m - ref.origin) / ref.u).astype(np.int64)
    hi = np.rint((fs.hi_m - ref.origin) / ref.u).astype(np.int64)
    for a, b in zip(lo, hi, strict=True):
        cover[a[0]:b[0], a[1]:b[1], a[2]:b[2]] += 1
    return cover


@pytest.mark.parametrize("seed", range(N_FIELDS))
def test_free_union_is_the_free_lattice(seed):
    case = field_case(seed)
    fs, ref = case.free, case.ref
    assert fs.min_cell_m == RES_M / 4
    # cells are lattice-aligned boxes inside the bounds
    assert np.all(fs.lo_m >= fs.bounds_m[0]) and np.all(fs.hi_m <= fs.bounds_m[1])
    cover = covered_lattice(fs, ref)
    assert cover.max() <= 1  # disjoint
    assert np.array_equal(cover == 1, ref.free)  # the same union, cell for cell
    vol = float(np.sum(np.prod(fs.hi_m - fs.lo_m, axis=1)))
    assert vol == pytest.approx(ref.free.sum() * ref.u ** 3, rel=1e-12)
    # random points: in a free cell iff their lattice cell is free
    rng = np.random.default_rng(1000 + seed)
    pts = rng.uniform(fs.bounds_m[0], fs.bounds_m[1], (3000, 3))
    assert np.array_equal(fs.is_free(pts), ref.free_at(pts))
    loc = fs.locate(pts)
    ok = loc >= 0
    assert np.all((fs.lo_m[loc[ok]] <= pts[ok]) & (pts[ok] < fs.hi_m[loc[ok]]))
    # cells bigger than the lattice exist (the octree merges)
    assert np.max(fs.hi_m - fs.lo_m) >= 4 * fs.min_cell_m


def _face_pairs(lo: np.ndarray, hi: np.ndarray) -> set[tuple[int, int]]:
    """All pairs of boxes sharing a face patch of positive area, O(n^2)."""
    out: set[tuple[int, int]] = set()
    for i in range(len(lo)):
        touch = (hi[i] == lo) | (lo[i] == hi)  # per axis
        over = (np.minimum(hi[i], hi) - np.maximum(lo[i], lo)) > 0
        for a in range(3):
            b, c = [k for k in range(3) if k != a]
            for j in np.flatnonzero(touch[:, a] & over[:, b] & over[:, c]):
                if j != i:
                    out.add((min(i, int(j)), max(i, int(j))))
    return out


@pytest.mark.parametrize("seed", range(0, N_FIELDS, 13))
def test_graph_is_exactly_the_face_adjacency(seed):
    fs = field_case(seed).free
    g = fs.graph.tocoo()
    assert (abs(fs.graph - fs.graph.T) > 1e-12).nnz == 0  # symmetric
    assert np.all(g.data > 0)
    edges = {(min(int(a), int(b)), max(int(a), int(b))) for a, b in zip(g.row, g.col,
                                                                          strict=True)}
    lo, hi = fs.lo_keys, fs.hi_keys
    assert edges == _face_pairs(lo, hi)
    # weight = centre -> patch centre -> centre
    for a, b, w in list(zip(g.row, g.col, g.data, strict=True))[:500]:
        f = fs.patch_centre(a, b)
        want = np.linalg.norm(fs.centres_m[a] - f) + np.linalg.norm(f - fs.centres_m[b])
        assert w == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_unmerged_cubes_are_the_same_space(seed):
    """merge_cap = 1 keeps the octree's cubes: same union, more cells, same components."""
    case = field_case(seed)
    cubes = FreeSpace.build(case.decomp, RADIUS_M, merge_cap=1)
    assert cubes.n_cells > case.free.n_cells
    assert np.array_equal(covered_lattice(cubes, case.ref) == 1, case.ref.free)
    assert covered_lattice(cubes, case.ref).max() <= 1
    inner = np.all((cubes.lo_m > BOUNDS[0]) & (cubes.hi_m < BOUNDS[1]), axis=1)
    edge = cubes.hi_keys - cubes.lo_keys
    assert np.all(np.diff(edge[inner], axis=1) == 0)  # cubes (the bounds clip the others)
    n1, _ = csgraph.connected_components(cubes.graph, directed=False)
    n2, _ = csgraph.connected_components(case.free.graph, directed=False)
    assert n1 == n2
    assert np.max(case.free.hi_keys - case.free.lo_keys) >= 2  # runs were joined


def test_components_are_the_lattice_components():
    """Same connected components as the 6-connected reference, cell for cell."""
    for seed in range(0, N_FIELDS, 5):
        case = field_case(seed)
        fs, ref = case.free, case.ref
        _, lab = csgraph.connected_components(fs.graph, directed=False)
        ref_lab = ref.labels[ref.index(fs.centres_m)]
        assert np.all(ref_lab > 0)
        # a bijection between the labels
        pairs = set(zip(lab.tolist(), ref_lab.tolist(), strict=True))
        assert len(pairs) == len(set(lab.tolist())) == len(set(ref_lab.tolist()))
        assert len(set(ref_lab.tolist())) == len(np.unique(ref.labels)) - 1


def _wall_with_gap(gap_m: float) -> list:
    """Wall at x = 10..12 across the whole workspace, a full-height gap at y 4..4+gap."""
    return [Box([11.0, 2.0, 5.0], [2.0, 4.0, 10.0]),
            Box([11.0, (4.0 + gap_m + 20.0) / 2, 5.0], [2.0, 16.0 - gap_m, 10.0])]


@pytest.mark.parametrize(("gap_m", "min_cell_m", "through"),
                         [(6.0, 0.25, True), (4.0, 0.25, False), (6.0, 0.5, False)])
def test_narrow_gap_needs_quarter_cells(gap_m, min_cell_m, through):
    """Two diameters + two margins + two cells (6 m) leaves the centre a 1 m channel:
    found at resolution / 4, not at / 2; a 4 m gap is closed."""
    d = decompose(_wall_with_gap(gap_m), 1.0, bounds_m=[[0, 0, 0], [24, 20, 10]])
    fs = FreeSpace.build(d, RADIUS_M, min_cell_m=min_cell_m)
    s, g = fs.locate([[3.0, 10.0, 5.0], [20.0, 10.0, 5.0]])
    assert s >= 0 and g >= 0
    _, lab = csgraph.connected_components(fs.graph, directed=False)
    assert bool(lab[s] == lab[g]) is through


def test_bad_min_cell_is_a_clear_error():
    d = decompose(_wall_with_gap(6.0), 1.0, bounds_m=[[0, 0, 0], [24, 20, 10]])
    with pytest.raises(ValueError, match="min_cell"):
        FreeSpace.build(d, RADIUS_M, min_cell_m=0.3)
    with pytest.raises(ValueError, match="radius"):
        FreeSpace.build(d, math.nan)


def test_empty_workspace_is_one_free_region():
    d = decompose([], 1.0, bounds_m=[[-8, -8, 0], [8, 8, 4]])
    fs = FreeSpace.build(d, RADIUS_M)
    assert fs.n_cells < 50  # big cells
    vol = float(np.sum(np.prod(fs.hi_m - fs.lo_m, axis=1)))
    assert vol == pytest.approx(16 * 16 * 4)
    assert fs.is_free([[0.0, 0.0, 1.0], [100.0, 0.0, 1.0]]).tolist() == [True, False]
