"""The obstacle missions of issue 15 (config/missions/obstacles/) and the seeded random
worlds of sitl_harness/worlds.py: they load through the real loader and their geometry
is what their headers (and docs/obstacles.md "Missions") say, checked on the real map
(the decomposition, the brute-force reference and the FCL octree the guard uses)."""

from __future__ import annotations

import math
from functools import cache
from typing import Any

import numpy as np
import pytest
import yaml
from helpers.paths import MISSIONS

from companion.mission.loader import load_mission, mission_from_raw
from companion.mission.model import Mission
from companion.navigation.scenario import initial_state, target_path
from obstacles.brute_force import capsule_hits, point_box_distance_sq
from obstacles.decomposition import CellDecomposition, decompose
from obstacles.occupancy import OccupancyMap, map_from_decomposition
from obstacles.primitives import primitive_from_spec
from sitl_harness import worlds

NEW = ("narrow_gap", "u_trap", "window", "maze_two_floor", "urban_canyon", "forest_fast",
       "wall_gap16")
R = 1.5  # radius 0.5 + safety margin 1.0, the same in every new mission


@cache
def _mission(name: str) -> Mission:
    return load_mission(MISSIONS / "obstacles" / f"{name}.yaml")


def _raw(name: str) -> dict[str, Any]:
    return yaml.safe_load((MISSIONS / "obstacles" / f"{name}.yaml").read_text())


@cache
def _decomp(name: str) -> CellDecomposition:
    m = _mission(name)
    assert m.map is not None
    return decompose(m.obstacles, m.map.resolution_m, bounds_m=m.map.bounds_m)


@cache
def _map(name: str, backend: str) -> OccupancyMap:
    return map_from_decomposition(_decomp(name), backend)


def _cell_clearance(decomp: CellDecomposition, points: np.ndarray) -> np.ndarray:
    """Distance of each point to the nearest occupied cell, by brute force."""
    boxes = decomp.merged_occupied_boxes_m
    return np.array([math.sqrt(float(np.min(point_box_distance_sq(p, boxes))))
                     for p in points])


def _shape_clearance(mission: Mission, points: np.ndarray) -> np.ndarray:
    """Exact distance of each point to the nearest obstacle shape (primitives' own)."""
    shapes = [primitive_from_spec(s) for s in mission.obstacles]
    return np.array([min(max(s.distance_to_point(p), 0.0) for s in shapes) for p in points])


def _path(mission: Mission) -> np.ndarray:
    return target_path(mission)[2]


def _initial_run_hits(mission: Mission, decomp: CellDecomposition) -> bool:
    """Does the capsule (radius R) along the simulator's initial velocity, as far as
    the vehicle flies before it can stop (0.3 s lag, then 8 m/s^2), meet a cell?"""
    v = mission.vehicles[0]
    state = initial_state(v, _path(mission)[0])
    speed = float(np.linalg.norm(state.v_m_s))
    run = 0.3 * speed + speed**2 / 16.0
    end = v.position_m + run * state.v_m_s / speed
    return capsule_hits(v.position_m, end, R, decomp.occupied_boxes_m)


@pytest.mark.parametrize("name", NEW)
def test_every_new_mission_loads_as_a_multicopter(name: str) -> None:
    m = _mission(name)
    v = m.vehicles[0]
    assert m.sample_time_s == 0.05 and v.radius_m == 0.5
    assert m.map is not None and m.map.resolution_m == 1.0 and m.map.safety_margin_m == 1.0
    assert m.map.bounds_m is not None  # explicit, tight bounds
    assert v.dynamics.time_constant_s == 0.3 and v.dynamics.max_accel_m_s2 == 8.0
    assert len(m.obstacles) >= 2


@pytest.mark.parametrize("name", NEW)
def test_the_straight_path_is_blocked_and_start_and_target_path_are_free(name: str) -> None:
    """At t = 0 the capsule of radius R from the start to the target meets an occupied
    cell (brute force and the guard's FCL octree agree); the start and the target's
    whole path over max_time keep R + 1 m from every shape, R from every occupied cell,
    and stay inside the bounds."""
    m = _mission(name)
    p_V, path = m.vehicles[0].position_m, _path(m)
    for backend in ("brute_force", "fcl_octree"):
        assert _map(name, backend).sweep_hits(p_V, path[0], R), (name, backend)
    pts = np.vstack([p_V, path[::4]])
    assert _shape_clearance(m, pts).min() >= R + 1.0, name
    assert _cell_clearance(_decomp(name), pts).min() > R, name
    b = m.map.bounds_m
    assert np.all(pts > b[0] + R) and np.all(pts < b[1] - R), name


@pytest.mark.parametrize("name", NEW)
def test_the_vehicle_can_stop_before_anything_and_cannot_leave_the_map(name: str) -> None:
    """The vehicle starts at speed: its run until it can stop is free of the cells. The
    map is blank beyond its bounds (the guard keeps only to the floor), so a geofence 1 m
    (< R) beyond them ends a run that goes round a wall outside the map."""
    m = _mission(name)
    assert not _initial_run_hits(m, _decomp(name)), name
    assert m.geofence is not None and m.map is not None and m.geofence.action == "hold"
    assert np.allclose(m.geofence.bounds_m, m.map.bounds_m + np.array([[-1.0], [1.0]])), name


def _free_at(decomp: CellDecomposition, pts: np.ndarray) -> np.ndarray:
    return ~decomp.occupied_at(pts)


def test_the_narrow_gap_is_six_metres_and_four_cells_off_the_line_of_sight() -> None:
    """Two diameters + two margins + two cells = 6 m between the wall's boxes; at 1 m
    cells four free cells stay across it (the closed-set rule), and nowhere else in the
    wall; the gap is off the line of sight (y = 0)."""
    m = _mission("narrow_gap")
    v = m.vehicles[0]
    assert m.map is not None
    wall = sorted((b.center_m[1] - b.size_m[1] / 2, b.center_m[1] + b.size_m[1] / 2)
                  for b in m.obstacles)
    gap = wall[1][0] - wall[0][1]
    assert gap == pytest.approx(2 * (2 * v.radius_m) + 2 * m.map.safety_margin_m
                                + 2 * m.map.resolution_m) == 6.0
    b = m.map.bounds_m
    ys = np.arange(b[0, 1] + 0.5, b[1, 1], 1.0)
    for z in (b[0, 2] + 0.5, 20.5, b[1, 2] - 0.5):  # ground to top
        free = _free_at(_decomp("narrow_gap"), np.column_stack(
            [np.full_like(ys, 61.0), ys, np.full_like(ys, z)]))
        assert ys[free].tolist() == [11.5, 12.5, 13.5, 14.5]
    assert wall[0][1] > 0.0  # the gap starts beside the line of sight, not on it


def test_the_u_trap_is_deeper_than_the_detection_range_and_faces_the_vehicle() -> None:
    m = _mission("u_trap")
    assert m.map is not None
    lo = np.array([b.center_m - b.size_m / 2 for b in m.obstacles])
    hi = np.array([b.center_m + b.size_m / 2 for b in m.obstacles])
    mouth_x, back_x = lo[:, 0].min(), lo[:, 0].max()  # the back wall starts farthest
    assert back_x - mouth_x > m.map.detection_range_m
    p_V, p_G = m.vehicles[0].position_m, _path(m)[0]
    assert p_V[0] < mouth_x and p_G[0] > hi[:, 0].max()  # vehicle before, target behind
    # centred on the line of sight: the side walls are symmetric about it, and the line
    # of sight enters the open mouth (the first occupied cell it meets is the back wall)
    sides = sorted(b.center_m[1] for b in m.obstacles if b.size_m[1] == 2.0)
    assert sides[0] == -sides[1] and p_V[1] == 0.0 == p_G[1]
    s = np.linspace(0.0, 1.0, 2001)[:, None]
    los = p_V + s * (p_G - p_V)
    hit = los[~_free_at(_decomp("u_trap"), los)]
    assert hit[:, 0].min() >= back_x - 1.0
    inside = los[(los[:, 0] > mouth_x + 1) & (los[:, 0] < back_x - 1)]
    assert _cell_clearance(_decomp("u_trap"), inside[::50]).min() > R  # deep, not narrow


def test_the_window_is_above_the_line_of_sight_and_the_only_way_through() -> None:
    m = _mission("window")
    d = _decomp("window")
    yz = np.array([(y, z) for y in np.arange(-29.5, 30.0) for z in np.arange(0.5, 40.0)])
    free = _free_at(d, np.column_stack([np.full(len(yz), 61.0), yz]))
    win = yz[free]
    assert len(win) == 36  # the 8 m square leaves 6 x 6 free cells
    top_los = max(m.vehicles[0].position_m[2], _path(m)[:, 2].max())
    assert win[:, 1].min() - 0.5 > top_los + R + 10.0  # well above: a climb
    assert np.all(np.abs(win[:, 0]) < 4.0)


def test_the_maze_has_two_floors_and_one_opening_between_them() -> None:
    m = _mission("maze_two_floor")
    d = _decomp("maze_two_floor")
    slab = [b for b in m.obstacles if b.size_m[2] == 2.0]
    z_lo, z_hi = slab[0].center_m[2] - 1.0, slab[0].center_m[2] + 1.0
    assert all(b.center_m[2] == slab[0].center_m[2] for b in slab)
    assert m.vehicles[0].position_m[2] < z_lo - R and _path(m)[:, 2].min() > z_hi + R
    xy = np.array([(x, y) for x in np.arange(0.5, 60.0) for y in np.arange(0.5, 60.0)])
    free = xy[_free_at(d, np.column_stack([xy, np.full(len(xy), 12.0)]))]
    # one opening: its free cells form one square, 8 x 8 (10 m less a cell each side)
    assert len(free) == 64
    assert np.ptp(free[:, 0]) == 7.0 and np.ptp(free[:, 1]) == 7.0
    walls = [b for b in m.obstacles if b.size_m[2] != 2.0]
    below = [b for b in walls if b.center_m[2] < z_lo]
    above = [b for b in walls if b.center_m[2] > z_hi]
    assert len(below) >= 2 and len(above) >= 2


def test_the_urban_canyon_hides_the_target_for_part_of_the_engagement() -> None:
    """From the start the target is behind a building at t = 0 and in plain sight (the
    capsule free) while it crosses the vehicle's street; its heading is an expression of t
    (straight, then a turn); buildings reach the top."""
    m = _mission("urban_canyon")
    occ = _map("urban_canyon", "fcl_octree")
    p_V, path = m.vehicles[0].position_m, _path(m)
    seen = [not occ.sweep_hits(p_V, p, R) for p in path[::10]]
    assert not seen[0] and any(seen) and not all(seen)
    assert m.target.heading(np.array(0.0), np.array(0.0)) == pytest.approx(math.pi / 2)
    assert m.target.heading(np.array(200.0), np.array(10.0)) > math.pi / 2 + 0.5
    assert m.map is not None
    assert all(b.center_m[2] + b.size_m[2] / 2 == m.map.bounds_m[1, 2] for b in m.obstacles)


def test_the_fast_forest_is_dense_seeded_and_at_speed() -> None:
    m = _mission("forest_fast")
    v = m.vehicles[0]
    assert 15.0 <= v.speed_m_s <= 20.0 and len(m.obstacles) >= 150
    c = np.array([t.center_m[:2] for t in m.obstacles])
    dist = np.linalg.norm(c[:, None] - c[None], axis=2) + np.eye(len(c)) * 1e9
    assert dist.min() >= 8.0 - 1e-9
    # the positions are the seeded generator's, as the header says
    path = worlds.target_positions({"target": {"position": [175, 0, 5], "speed": 2,
                                               "heading": "0 + 0.2000*t"},
                                    "sample_time": 0.05, "max_time": 45})
    assert np.allclose(path, _path(m))
    gen = worlds.forest_trunks(15, 150, (15, -40), (195, 40), 8.0, (0.3, 0.6), 10.0,
                               keep_out=np.vstack([worlds.initial_run(_raw("forest_fast")),
                                                   path]),
                               keep_out_m=worlds.CLEARANCE_M)
    assert [g["cylinder"]["center"][:2] for g in gen] == [list(t.center_m[:2])
                                                          for t in m.obstacles]
    assert [g["cylinder"]["radius"] for g in gen] == [t.radius_m for t in m.obstacles]
    assert m.map is not None
    assert all(t.center_m[2] + t.height_m / 2 == m.map.bounds_m[1, 2] for t in m.obstacles)


def test_wall_gap16_is_the_issues_failure() -> None:
    m = _mission("wall_gap16")
    v = m.vehicles[0]
    assert m.map is not None
    assert v.radius_m + m.map.safety_margin_m == R and m.map.detection_range_m == 40.0
    assert v.speed_m_s == 20.0 and m.target.speed_m_s == 5.0
    wall = sorted((b.center_m[1] - b.size_m[1] / 2, b.center_m[1] + b.size_m[1] / 2)
                  for b in m.obstacles)
    assert wall[1][0] - wall[0][1] == 16.0 and 0.0 < wall[0][1] <= R + 1.0  # just beside
    assert _path(m)[:, 0].min() > max(b.center_m[0] for b in m.obstacles) + 10  # behind


# ---------------------------------------------------------------------------------
# the random worlds

FAMILY = worlds.world_family(100)


def _load(mission: dict[str, Any]) -> Mission:
    return mission_from_raw(mission, {}, mission["name"], None)


def test_random_worlds_are_deterministic_and_varied() -> None:
    assert worlds.world_family(100) == FAMILY
    assert worlds.random_world(7, "maze") == worlds.random_world(7, "maze")
    assert worlds.random_world(7, "maze") != worlds.random_world(8, "maze")
    assert worlds.world_family(8, seed=1) != FAMILY[:8]
    names = [n for n, _ in FAMILY]
    assert len(set(names)) == 100
    kinds = [n.rsplit("_", 1)[0] for n in names]
    assert {k: kinds.count(k) for k in worlds.KINDS} == dict.fromkeys(worlds.KINDS, 25)
    for kind in worlds.KINDS:  # no two worlds of a kind alike, and their shapes vary
        same = [m for n, m in FAMILY if n.startswith(kind)]
        assert len({str({**m, "name": ""}) for m in same}) == 25, kind
        assert len({str(m["obstacles"]) for m in same}) >= 20, kind
    with pytest.raises(ValueError, match="unknown world kind"):
        worlds.random_world(0, "volcano")


def test_every_random_world_loads() -> None:
    for name, mission in FAMILY:
        m = _load(mission)
        assert m.name == name and m.obstacles


def _wall_gaps(mission: dict[str, Any]) -> list[tuple[float, float, float, float]]:
    """The free part of a wall_gap world's wall plane, sampled every 0.25 m: (y_lo,
    y_hi, z_lo, z_hi) of its samples, one entry (the gap)."""
    b = np.asarray(mission["map"]["bounds"], float)
    x = mission["obstacles"][0]["box"]["center"][0]
    ys, zs = np.arange(b[0, 1], b[1, 1], 0.25), np.arange(b[0, 2], b[1, 2], 0.25)
    yy, zz = np.meshgrid(ys, zs, indexing="ij")
    pts = np.column_stack([np.full(yy.size, x), yy.ravel(), zz.ravel()])
    free = pts[worlds.shape_distance(mission["obstacles"], pts) > 0.0]
    return [(free[:, 1].min(), free[:, 1].max(), free[:, 2].min(), free[:, 2].max())]


def test_random_wall_gaps_are_off_the_line_of_sight_and_wide_enough() -> None:
    offsets, widths = [], []
    for name, mission in FAMILY:
        if not name.startswith("wall_gap"):
            continue
        (y_lo, y_hi, z_lo, z_hi), = _wall_gaps(mission)
        # the boxes are closed and their faces lie on the samples: the gap is one sample
        # spacing wider than the free samples span on each side
        width = y_hi - y_lo + 0.5
        assert width >= 6.0 - 1e-9 and z_hi - z_lo + 0.5 >= 6.0 - 1e-9, name
        assert min(abs(y_lo), abs(y_hi)) >= 0.5 and y_lo * y_hi > 0, name  # off y = 0
        offsets.append(min(abs(y_lo), abs(y_hi)) * np.sign(y_lo + y_hi))
        widths.append(width)
    assert min(offsets) < 0 < max(offsets) and len(set(widths)) >= 4


def test_random_u_traps_are_deeper_than_their_detection_range() -> None:
    depths = []
    for name, mission in FAMILY:
        if not name.startswith("u_trap"):
            continue
        lo = [np.asarray(o["box"]["center"]) - np.asarray(o["box"]["size"]) / 2
              for o in mission["obstacles"]]
        depth = lo[0][0] - min(v[0] for v in lo)  # back wall (first) to the mouth
        assert depth > mission["map"]["detection_range"], name
        depths.append(depth)
    assert len(set(depths)) >= 5


@pytest.mark.parametrize("i", range(0, 100, 7))
def test_random_world_start_and_target_path_are_free_on_the_map(i: int) -> None:
    """On the built map (brute force over the occupied cells): the start and the
    target's path over max_time keep R + 1 m from every occupied cell (the generator
    keeps R + 1 m + a cell diagonal from the shapes)."""
    name, raw = FAMILY[i]
    m = _load(raw)
    assert m.map is not None
    d = decompose(m.obstacles, m.map.resolution_m, bounds_m=m.map.bounds_m)
    path = _path(m)
    assert np.allclose(path, worlds.target_positions(raw))  # the generator's own sampling
    pts = np.vstack([m.vehicles[0].position_m, path[::5]])
    assert _cell_clearance(d, pts).min() >= R + 1.0 - 1e-9, name
    assert _shape_clearance(m, pts).min() >= worlds.CLEARANCE_M - 1e-9, name
    assert not _initial_run_hits(m, d), name
    assert m.geofence is not None
    assert np.allclose(m.geofence.bounds_m, m.map.bounds_m + np.array([[-1.0], [1.0]])), name


def test_random_walls_and_traps_block_the_line_of_sight_at_t0() -> None:
    """Every wall_gap and u_trap world of the family: the capsule of radius R from the
    start to the target at t = 0 meets an occupied cell of the guard's FCL octree."""
    for name, raw in FAMILY:
        if not name.startswith(("wall_gap", "u_trap")):
            continue
        m = _load(raw)
        assert m.map is not None
        d = decompose(m.obstacles, m.map.resolution_m, bounds_m=m.map.bounds_m)
        occ = map_from_decomposition(d, "fcl_octree")
        assert occ.sweep_hits(m.vehicles[0].position_m, m.target.position_m, R), name


def test_shape_distance_is_the_primitives_distance() -> None:
    rng = np.random.default_rng(3)
    _, raw = FAMILY[3]  # a clutter world: spheres and cylinders
    m = _load(raw)
    pts = rng.uniform([-10, -20, 0], [60, 20, 25], size=(300, 3))
    assert np.allclose(worlds.shape_distance(raw["obstacles"], pts), _shape_clearance(m, pts))
    kinds = {next(iter(o)) for o in raw["obstacles"]}
    assert kinds == {"sphere", "cylinder"}
    assert worlds.segment_hits(raw["obstacles"], [0, 0, -5], [0, 0, -5]) is False
