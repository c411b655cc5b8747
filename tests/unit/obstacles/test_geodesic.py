"""The obstacle-aware oracle: geodesic field over free space and t*_obs (obstacles.geodesic).

Tolerances come from the method (obstacles/geodesic.py): second-order fast marching on a
lattice of spacing h is within 0.5 h of the Euclidean distance in open space; around an
obstacle the marched distance lies between the shortest path at clearance R - h sqrt(3)
(the conservative mask) and the one at clearance R.
"""

from __future__ import annotations

import itertools
import json
import math

import jsonschema
import numpy as np
import pytest
from helpers.obstacle_scenes import SCENE, SCENE_BOUNDS, SCENE_RES
from helpers.paths import SCHEMAS
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from companion.campaign.outcome import VehicleOutcome, outcome_json, summarize
from companion.campaign.tally import Tally, summarize_tallies
from companion.cli.main import main
from guidance.oracle import oracle_time_piecewise
from obstacles.decomposition import decompose
from obstacles.geodesic import geodesic_field, oracle_obstacles_time
from obstacles.geodesic_lattice import blocked_mask, choose_lattice
from obstacles.primitives import Box, Sphere

R = 1.5  # body radius 0.5 + margin 1.0, the wall mission's guard radius
H = 0.5  # lattice spacing of these tests (the default for 1 m cells)
OPEN_BOUNDS = [[0.0, 0.0, 0.0], [40.0, 30.0, 20.0]]
# a wall x = 20..22 (occupied cells) across y = -20..30, z = 0..30, one gap y = 11..15;
# the faces are off the 1 m grid so the occupied cells are exactly x 20..22, y ..11 / 15..
WALL_BOUNDS = [[0.0, -20.0, 0.0], [40.0, 30.0, 30.0]]
WALL = [Box([21.0, -4.75, 15.0], [1.0, 30.5, 31.0]), Box([21.0, 23.0, 15.0], [1.0, 14.0, 31.0])]
START = np.array([12.0, 2.0, 10.0])
GOAL = np.array([30.0, 2.0, 10.0])  # behind the wall; straight line 18 m


def _clearance(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Brute force: exact distance of each point to the union of closed boxes."""
    out = np.full(len(points), np.inf)
    for lo, hi in boxes:
        gap = np.maximum(np.maximum(lo - points, points - hi), 0.0)
        out = np.minimum(out, np.linalg.norm(gap, axis=1))
    return out


def _detour(radius: float, c1: np.ndarray, c2: np.ndarray) -> float:
    """Shortest planar path START -> GOAL over the edge of the lower wall inflated by
    ``radius``: tangent to the circle at corner c1, arc, along the top, arc, tangent."""

    def leg(p: np.ndarray, c: np.ndarray, sign: float) -> tuple[float, float]:
        v = c - p
        d = float(np.linalg.norm(v))
        return math.sqrt(d * d - radius**2), math.atan2(v[1], v[0]) + sign * math.asin(radius / d)

    l1, a1 = leg(START[:2], c1, 1.0)
    l2, a2 = leg(GOAL[:2], c2, -1.0)
    return l1 + l2 + radius * (a1 + math.pi - a2) + float(c2[0] - c1[0])


@pytest.fixture(scope="module")
def wall():
    decomp = decompose(WALL, 1.0, bounds_m=WALL_BOUNDS)
    return decomp, geodesic_field(decomp, R, START, spacing_m=H)


@pytest.fixture(scope="module")
def open_field():
    decomp = decompose([], 1.0, bounds_m=OPEN_BOUNDS)
    return geodesic_field(decomp, R, [5.0, 5.0, 10.0])


def test_open_space_distance_is_euclidean_within_half_a_spacing(open_field):
    f = open_field
    assert f.spacing_m == H and not f.coarsened and f.start_free
    p = np.random.default_rng(0).uniform(OPEN_BOUNDS[0], OPEN_BOUNDS[1], (3000, 3))
    err = f.distance_m(p) - np.linalg.norm(p - [5.0, 5.0, 10.0], axis=1)
    assert np.all(err >= 0.0)  # clamped below by the straight line
    assert np.max(err) <= 0.5 * H
    # outside the workspace (beside it, above it): still a lower bound, finite
    far = np.array([[-30.0, 5.0, 10.0], [20.0, 15.0, 80.0]])
    assert np.all(np.isfinite(f.distance_m(far)))
    assert np.isinf(f.distance_m([[5.0, 5.0, -1.0]])[0])  # under the floor


def test_mask_is_the_exact_clearance_threshold():
    decomp = decompose(SCENE, SCENE_RES, bounds_m=SCENE_BOUNDS)
    lat = choose_lattice(decomp, 2.0, spacing_m=0.6)
    blocked = blocked_mask(decomp, lat)
    rng = np.random.default_rng(3)
    idx = rng.integers(0, lat.shape, size=(6000, 3))
    pts = lat.origin_m + idx * lat.spacing_m
    clear = _clearance(pts, decomp.merged_occupied_boxes_m)
    thr = lat.radius_m - lat.inflation_m
    assert thr > 0
    assert np.array_equal(blocked[idx[:, 0], idx[:, 1], idx[:, 2]], clear <= thr)
    assert 0 < blocked.mean() < 0.5  # the scene is there, and mostly free


def test_wall_gap_distance_is_the_detour_round_the_inflated_edge(wall):
    decomp, f = wall
    lower = decomp.merged_occupied_boxes_m[0]  # x 20..22, y -20..11
    assert lower[1, 1] == 11.0 and lower[0, 0] == 20.0 and lower[1, 0] == 22.0
    c1, c2 = np.array([20.0, 11.0]), np.array([22.0, 11.0])
    d = f.distance_m([GOAL])[0]
    at_r = _detour(R, c1, c2)  # what the vehicle's centre must fly
    at_mask = _detour(R - f.lattice.inflation_m, c1, c2)  # the mask's clearance
    assert at_mask <= d <= at_r
    assert d > float(np.linalg.norm(GOAL - START)) + 5.0  # not through the wall


def _polyline(radius: float, c1: np.ndarray, c2: np.ndarray, n: int = 6) -> np.ndarray:
    """START -> GOAL round the two corners by polygons circumscribing circles of
    ``radius`` (each vertex where two tangent lines of the circle meet), at z = 10."""

    def tangent_angle(p: np.ndarray, c: np.ndarray, sign: float) -> float:
        v = c - p
        return math.atan2(v[1], v[0]) + sign * math.asin(radius / float(np.linalg.norm(v)))

    arcs = ((c1, tangent_angle(START[:2], c1, 1.0) + math.pi / 2, math.pi / 2),
            (c2, math.pi / 2, tangent_angle(GOAL[:2], c2, -1.0) - math.pi / 2))
    pts = [START]
    for c, a0, a1 in arcs:  # clockwise from a0 to a1
        step = (a0 - a1) / n
        for k in range(n):
            a = a0 - (k + 0.5) * step
            r = radius / math.cos(step / 2)
            pts.append(np.array([c[0] + r * math.cos(a), c[1] + r * math.sin(a), 10.0]))
    pts.append(GOAL)
    return np.array(pts)


def test_lower_bound_against_a_brute_force_checked_polyline(wall):
    decomp, f = wall
    boxes = decomp.merged_occupied_boxes_m
    path = _polyline(R + 0.02, np.array([20.0, 11.0]), np.array([22.0, 11.0]))
    s = np.linspace(0.0, 1.0, 400)[:, None]
    samples = np.concatenate([a + s * (b - a) for a, b in itertools.pairwise(path)])
    assert np.min(_clearance(samples, boxes)) > R  # every sampled point is flyable
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    d = f.distance_m(path)
    # D of every vertex <= the polyline's length to it, the goal's included (at the
    # start itself trilinear interpolation of the cone |p - s| gives up to h sqrt(3)/2)
    assert d[0] <= H * math.sqrt(3.0) / 2
    assert np.all(d[1:] <= along[1:] + 1e-9)
    # beyond the lattice (x > 40 + pad): the way through the gap, then straight on
    far = np.array([60.0, 2.0, 10.0])
    d_far = f.distance_m([far])[0]
    assert float(np.linalg.norm(far - START)) + 3.0 < d_far
    assert d_far <= along[-1] + float(np.linalg.norm(far - GOAL))
    assert along[-1] < _detour(R, np.array([20.0, 11.0]), np.array([22.0, 11.0])) + 0.2


def test_random_sphere_fields_lower_bound_grid_paths():
    """On random sphere fields: D(goal) <= the length of a 26-neighbour grid path
    found by Dijkstra through brute-force-checked free nodes and edges."""
    rng = np.random.default_rng(11)
    b = np.array([[0.0, 0.0, 0.0], [30.0, 20.0, 12.0]])
    for _ in range(3):
        spheres = [Sphere(rng.uniform([8, 2, 2], [22, 18, 10]), float(rng.uniform(1.5, 3.5)))
                   for _ in range(6)]
        decomp = decompose(spheres, 1.0, bounds_m=b)
        boxes = decomp.merged_occupied_boxes_m
        g = 1.0
        ax = [np.arange(b[0, a], b[1, a] + 1e-9, g) for a in range(3)]
        grid = np.stack(np.meshgrid(*ax, indexing="ij"), -1).reshape(-1, 3)
        free = _clearance(grid, boxes) > R + 0.05
        shape = tuple(len(a) for a in ax)
        ids = np.arange(len(grid)).reshape(shape)
        rows, cols, w = [], [], []
        for off in np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1])).reshape(3, -1).T:
            if not off.any() or tuple(off) < (0, 0, 0):
                continue
            sl_a = tuple(slice(max(0, -o), n - max(0, o)) for o, n in zip(off, shape, strict=True))
            sl_b = tuple(slice(max(0, o), n - max(0, -o)) for o, n in zip(off, shape, strict=True))
            ia, ib = ids[sl_a].ravel(), ids[sl_b].ravel()
            ok = free[ia] & free[ib]
            ia, ib = ia[ok], ib[ok]
            mid = _clearance(0.5 * (grid[ia] + grid[ib]), boxes) > R + 0.05
            rows.append(ia[mid])
            cols.append(ib[mid])
            w.append(np.full(int(mid.sum()), g * float(np.linalg.norm(off))))
        n = len(grid)
        adj = coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(n, n)).tocsr()
        start, goal = np.array([2.0, 10.0, 6.0]), np.array([28.0, 10.0, 6.0])
        si = int(ids[2, 10, 6])
        gi = int(ids[28, 10, 6])
        assert free[si] and free[gi]
        grid_len = dijkstra(adj, directed=False, indices=si)[gi]
        f = geodesic_field(decomp, R, start)
        d = f.distance_m([goal])[0]
        assert np.isfinite(grid_len) and d <= grid_len
        assert d >= float(np.linalg.norm(goal - start))


def test_closed_box_is_unreachable():
    walls = [Box([10.0, 10.0, 5.5], [10.0, 10.0, 1.0]), Box([10.0, 10.0, 14.5], [10.0, 10.0, 1.0]),
             Box([5.5, 10.0, 10.0], [1.0, 10.0, 10.0]), Box([14.5, 10.0, 10.0], [1.0, 10.0, 10.0]),
             Box([10.0, 5.5, 10.0], [10.0, 1.0, 10.0]), Box([10.0, 14.5, 10.0], [10.0, 1.0, 10.0])]
    decomp = decompose(walls, 1.0, bounds_m=[[0.0, 0.0, 0.0], [20.0, 20.0, 20.0]])
    inside = np.array([[10.0, 10.0, 10.0]])
    outside = np.array([[1.0, 1.0, 1.0]])
    f = geodesic_field(decomp, 1.0, outside[0])
    assert np.isinf(f.distance_m(inside)[0])
    assert np.isinf(f.capture_distance_m(inside, 1.0)[0])
    assert np.isfinite(f.distance_m([[19.0, 19.0, 19.0]])[0])
    g = geodesic_field(decomp, 1.0, inside[0])
    assert np.isinf(g.distance_m(outside)[0]) and np.isfinite(g.distance_m(inside)[0])
    stay = oracle_obstacles_time(f, lambda t: inside[0], 10.0, 60.0, 0.05)
    assert stay is None


def test_oracle_equals_the_straight_line_oracle_in_open_space(open_field):
    v, Ts, rc, t_max = 8.0, 0.05, 1.0, 30.0
    p0, vel = np.array([35.0, 25.0, 12.0]), np.array([-1.0, 2.0, 0.5])
    ts = np.arange(0.0, t_max + Ts, Ts)
    p_G = p0 + ts[:, None] * vel
    t_star = oracle_time_piecewise(p_G, Ts, np.array([5.0, 5.0, 10.0]), v, rc, t_max)
    t_obs = oracle_obstacles_time(open_field, lambda t: p0 + t * vel, v, t_max, Ts, rc)
    assert t_star is not None and t_obs is not None
    assert t_star - 1e-9 <= t_obs <= t_star + H / v


def test_oracle_behind_the_wall_is_later_and_a_lower_bound(wall):
    _decomp, f = wall
    v, rc, Ts = 12.0, 1.0, 0.05
    t_star = oracle_time_piecewise(np.array([GOAL, GOAL]), 100.0, START, v, rc, 100.0)
    t_obs = oracle_obstacles_time(f, lambda t: GOAL, v, 60.0, Ts, rc)
    assert t_star is not None and t_obs is not None
    c1, c2 = np.array([20.0, 11.0]), np.array([22.0, 11.0])
    assert t_obs > t_star + 5.0 / v  # the detour is > 5 m longer
    assert t_obs <= (_detour(R, c1, c2) - rc) / v  # no vehicle keeping R is earlier
    assert oracle_obstacles_time(f, lambda t: GOAL, v, 0.5 * t_obs, Ts, rc) is None


def test_blocked_start_and_coarsening():
    decomp = decompose(WALL, 1.0, bounds_m=WALL_BOUNDS)
    f = geodesic_field(decomp, R, [21.0, 0.0, 10.0])  # inside the wall
    assert not f.start_free and np.all(np.isinf(f.distance_m([GOAL, START])))
    assert oracle_obstacles_time(f, lambda t: GOAL, 12.0, 60.0, 0.05) is None
    small = geodesic_field(decomp, R, START, max_points=100_000)
    assert small.coarsened and small.n_points <= 100_000 and small.spacing_m > H
    assert small.summary()["coarsened"] is True
    with pytest.raises(ValueError, match="spacing"):
        geodesic_field(decomp, R, START, spacing_m=0.0)


def test_fields_are_cached_per_decomposition_and_start(open_field):
    decomp = decompose([], 1.0, bounds_m=OPEN_BOUNDS)
    a = geodesic_field(decomp, R, [5.0, 5.0, 10.0], spacing_m=1.0)
    assert geodesic_field(decomp, R, [5.0, 5.0, 10.0], spacing_m=1.0) is a
    assert geodesic_field(decomp, R, [6.0, 5.0, 10.0], spacing_m=1.0) is not a
    other = decompose([], 1.0, bounds_m=OPEN_BOUNDS)  # equal content, another object
    assert geodesic_field(other, R, [5.0, 5.0, 10.0], spacing_m=1.0) is not a
    assert not a.nodes_m.flags.writeable


# A wall across the line of sight, its gap y = 7..14 (occupied cells) beside it: the
# shortest way is about 3.5 m longer than the straight line, a small map (fast field).
SMALL_WALL = """\
name: small_wall
sample_time: 0.05
max_time: 30
capture_radius: 1.0
vehicles:
  - name: chaser
    position: [0, 0, 10]
    speed: 12
    radius: 0.5
    limits: {v_min: 0.5, v_max: 12, M1: 1.0, M2: 1.2}
    guidance: {law: parallel}
target: {position: [45, 0, 10], speed: 2, flight_path_angle: "0", heading: "0"}
obstacles:
  - box: {center: [20.5, -9.25, 10], size: [1.5, 30.5, 21]}
  - box: {center: [20.5, 19.75, 10], size: [1.5, 10.5, 21]}
map: {resolution: 1.0, bounds: [[-5, -25, 0], [60, 25, 20]], safety_margin: 1.0,
      detection_range: 30}
"""


def _schema(name: str) -> jsonschema.Draft202012Validator:
    return jsonschema.Draft202012Validator(json.loads((SCHEMAS / name).read_text()))


def test_campaign_figures_pool_time_over_the_obstacle_oracle():
    outs = [VehicleOutcome("v", True, t, 0.5, 10.0, 0, t_obs) for t, t_obs in
            ((12.0, 11.0), (13.0, 11.5), (14.0, None))]
    outs.append(VehicleOutcome("v", False, None, 3.0, 10.0, 0, 11.0))  # not intercepted
    want = [12.0 / 11.0, 13.0 / 11.5]
    s = summarize(outs)
    assert s["time_over_oracle_obstacles"] == {
        "p50": round(float(np.percentile(want, 50)), 6),
        "p90": round(float(np.percentile(want, 90)), 6)}
    tally = Tally()
    for o in outs:
        tally.add(o)
    assert summarize_tallies([tally]) == s
    assert outcome_json(outs[0])["oracle_obstacles_time_s"] == 11.0
    assert outcome_json(outs[2])["oracle_obstacles_time_s"] is None
    # without obstacles (no t*_obs anywhere) the figures keep their keys of before
    plain = [VehicleOutcome("v", True, 12.0, 0.5, 10.0, 0)]
    assert "time_over_oracle_obstacles" not in summarize(plain)
    bare = Tally()
    bare.add(plain[0])
    assert summarize_tallies([bare]) == summarize(plain)
    # with one but no intercept: the key is there, its figures null
    missed = [VehicleOutcome("v", False, None, 3.0, 10.0, 0, 11.0)]
    assert summarize(missed)["time_over_oracle_obstacles"] == {"p50": None, "p90": None}


def test_simulate_compare_and_campaign_report_the_obstacle_oracle(tmp_path, capsys):
    path = tmp_path / "small_wall.yaml"
    path.write_text(SMALL_WALL)
    assert main(["simulate", str(path), "--json"]) == 0
    sim = json.loads(capsys.readouterr().out)
    _schema("simulate.schema.json").validate(sim)
    v = sim["vehicles"][0]
    assert v["oracle_obstacles_time_s"] > v["oracle_time_s"] + 2.0 / 12.0  # the detour
    assert v["intercepted"] and v["time_s"] >= v["oracle_obstacles_time_s"]
    assert main(["compare", str(path), "--laws", "parallel"]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0].split()[-2:] == ["t/oracle", "t/t*obs"]
    ratio = float(table[2].split()[-1])
    assert ratio == pytest.approx(v["time_s"] / v["oracle_obstacles_time_s"], abs=1e-3)
    assert main(["campaign", str(path), "--runs", "2", "--workers", "1", "--json",
                 "--no-progress", "--per-run"]) == 0
    camp = json.loads(capsys.readouterr().out)
    _schema("campaign.schema.json").validate(camp)
    assert camp["time_over_oracle_obstacles"]["p50"] >= 1.0
    runs = camp["per_run"]
    assert all(r["vehicles"][0]["oracle_obstacles_time_s"] == v["oracle_obstacles_time_s"]
               for r in runs)


def test_a_lattice_too_coarse_to_block_anything_is_the_straight_line():
    decomp = decompose(WALL, 1.0, bounds_m=WALL_BOUNDS)
    f = geodesic_field(decomp, R, START, spacing_m=1.0)  # delta = 1.73 > R: no mask
    assert f.lattice.inflation_m > R
    d = f.distance_m([GOAL])[0]
    # exact at the nodes; trilinear interpolation of the cone errs high by ~h**2 / (8 d)
    straight = float(np.linalg.norm(GOAL - START))
    assert straight <= d <= straight + 0.05


def test_a_start_outside_the_workspace_is_held_and_walls_are_not_rounded_outside():
    decomp = decompose(WALL, 1.0, bounds_m=WALL_BOUNDS)
    outside = np.array([-10.0, 2.0, 10.0])  # 10 m before the workspace's x face
    f = geodesic_field(decomp, R, outside, spacing_m=1.0)
    assert f.start_free and f.lattice.origin_m[0] <= -10.0
    assert np.isfinite(f.distance_m([GOAL])[0])
    # a wall across the whole workspace, from face to face: no way round it inside the
    # mapped volume (the map is blank outside it, the missions fence it), so inf
    full = decompose([Box([21.0, 5.0, 15.0], [1.0, 52.0, 32.0])], 1.0, bounds_m=WALL_BOUNDS)
    g = geodesic_field(full, R, START)
    assert g.start_free and np.isinf(g.distance_m([GOAL])[0])
    assert np.isfinite(g.distance_m([[10.0, 20.0, 20.0]])[0])
