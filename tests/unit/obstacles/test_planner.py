"""The global planner finds a path exactly when the fine lattice connects start and goal,
and every segment of it is free by brute force (issue 15)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from test_free_space import (
    BOUNDS,
    N_FIELDS,
    RADIUS_M,
    brute_clearance,
    field_case,
)

from obstacles.brute_force import capsule_hits
from obstacles.decomposition import decompose
from obstacles.free_space import FreeSpace
from obstacles.occupancy import map_from_decomposition
from obstacles.planner import PathPlanner, Plan, PlanStatus, segment_free
from obstacles.primitives import Box, Sphere

PAIRS = 3  # start / goal pairs per field


def _pairs(case, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Start left, goal right, at free lattice centres of the reference (jittered)."""
    rng = np.random.default_rng(500 + seed)
    ref = case.ref
    c = ref.centres(ref.free)
    left, right = c[c[:, 0] < 5.0], c[c[:, 0] > BOUNDS[1, 0] - 5.0]
    out = []
    for _ in range(PAIRS):
        a = left[rng.integers(len(left))] + rng.uniform(-0.1, 0.1, 3)
        b = right[rng.integers(len(right))] + rng.uniform(-0.1, 0.1, 3)
        out.append((a, b))
    return out


def assert_free_by_brute_force(plan: Plan, decomp, occupancy, radius_m: float) -> None:
    """Every segment: the exact capsule test, dense samples of the clearance, and the
    guard's own check."""
    occ = decomp.occupied_boxes_m
    merged = decomp.merged_occupied_boxes_m
    w = plan.waypoints_m
    assert len(w) >= 2
    for p0, p1 in itertools.pairwise(w):
        assert not capsule_hits(p0, p1, radius_m, occ), (p0, p1)
        n = max(2, math.ceil(np.linalg.norm(p1 - p0) / 0.02))
        s = np.linspace(0.0, 1.0, n + 1)[:, None]
        pts = p0 + s * (p1 - p0)
        if len(merged):
            assert np.all(brute_clearance(pts, merged) > radius_m - 1e-9)
        assert segment_free(occupancy, p0, p1, radius_m)


@pytest.fixture(scope="module")
def outcomes():
    """Every field's plans (Dijkstra, and rounded corners), and the reference answer."""
    rows = []
    for seed in range(N_FIELDS):
        case = field_case(seed)
        occupancy = map_from_decomposition(case.decomp)
        planner = PathPlanner(case.free, occupancy, RADIUS_M)
        rounded = PathPlanner(case.free, occupancy, RADIUS_M, turn_radius_m=3.0)
        for a, b in _pairs(case, seed):
            rows.append((seed, case, occupancy, a, b, case.ref.connected(a, b),
                         planner.plan(a, b), rounded.plan(a, b)))
    return rows


def test_plans_exactly_when_the_lattice_connects(outcomes):
    connected = [r[5] for r in outcomes]
    assert 10 <= sum(connected) <= len(connected) - 10  # both answers are exercised
    for seed, _, _, a, b, conn, plan, rounded in outcomes:
        want = PlanStatus.OK if conn else PlanStatus.NO_PATH
        assert plan.status is want, (seed, a, b)
        assert rounded.status is want, (seed, a, b)


def test_every_segment_is_free_by_brute_force(outcomes):
    for _, case, occupancy, a, b, _, plan, rounded in outcomes:
        for pl in (plan, rounded):
            if not pl.ok:
                assert math.isinf(pl.length_m)
                continue
            assert np.allclose(pl.waypoints_m[0], a) and np.allclose(pl.waypoints_m[-1], b)
            assert np.allclose(pl.goal_m, b)
            assert_free_by_brute_force(pl, case.decomp, occupancy, RADIUS_M)
            seg = np.linalg.norm(np.diff(pl.waypoints_m, axis=0), axis=1).sum()
            assert pl.length_m == pytest.approx(seg)
            assert pl.length_m >= np.linalg.norm(b - a) - 1e-9


def test_rounding_never_lengthens(outcomes):
    for _, _, _, _, _, _, plan, rounded in outcomes:
        if plan.ok:
            assert rounded.length_m <= plan.length_m + 1e-9


def test_lazy_theta_star_agrees_and_is_free():
    for seed in range(0, N_FIELDS, 6):
        case = field_case(seed)
        occupancy = map_from_decomposition(case.decomp)
        theta = PathPlanner(case.free, occupancy, RADIUS_M, method="theta")
        for a, b in _pairs(case, seed)[:2]:
            pl = theta.plan(a, b)
            assert pl.ok is case.ref.connected(a, b), (seed, a, b)
            if pl.ok:
                assert_free_by_brute_force(pl, case.decomp, occupancy, RADIUS_M)


def _wall(gap_m: float) -> list:
    return [Box([11.0, 2.0, 5.0], [2.0, 4.0, 10.0]),
            Box([11.0, (4.0 + gap_m + 20.0) / 2, 5.0], [2.0, 16.0 - gap_m, 10.0])]


@pytest.mark.parametrize(("gap_m", "status"), [(6.0, PlanStatus.OK), (4.0, PlanStatus.NO_PATH)])
def test_the_six_metre_gap_is_found_and_four_is_not(gap_m, status):
    d = decompose(_wall(gap_m), 1.0, bounds_m=[[0, 0, 0], [24, 20, 10]])
    occupancy = map_from_decomposition(d)
    planner = PathPlanner(FreeSpace.build(d, RADIUS_M), occupancy, RADIUS_M, turn_radius_m=2.0)
    plan = planner.plan([3.0, 10.0, 5.0], [20.0, 10.0, 5.0])
    assert plan.status is status
    if plan.ok:
        assert_free_by_brute_force(plan, d, occupancy, RADIUS_M)
        # through the gap (y 5..9 after the closed-cell rule), at the wall
        at_wall = plan.lookahead_point(np.array([10.0, 7.0, 5.0]), 0.0)
        assert 6.5 < at_wall[1] < 7.5


def _empty():
    d = decompose([], 1.0, bounds_m=[[-60, -60, 0], [60, 60, 20]])
    return d, PathPlanner(FreeSpace.build(d, RADIUS_M), map_from_decomposition(d), RADIUS_M)


def _straight_intercept(p0, v, target0, speed):
    r0 = target0 - p0
    a = v @ v - speed * speed
    b = 2 * (r0 @ v)
    c = r0 @ r0
    roots = np.roots([a, b, c])
    return min(float(t.real) for t in roots if abs(t.imag) < 1e-12 and t.real > 0)


@pytest.mark.parametrize("seed", range(4))
def test_intercept_in_empty_space_is_the_straight_line_intercept(seed):
    _, planner = _empty()
    rng = np.random.default_rng(seed)
    start = rng.uniform([-20, -20, 2], [0, 0, 18])
    t0 = rng.uniform([10, 0, 2], [30, 30, 18])
    v = rng.uniform(-4, 4, 3) * [1, 1, 0.1]
    speed = 15.0

    def target_at(t):
        return t0 + v * (t - 3.0)

    plan = planner.plan_intercept(start, speed, target_at, 3.0, 20.0)
    tau = _straight_intercept(start, v, t0, speed)
    assert plan.ok
    assert plan.t_go_s == pytest.approx(tau, abs=2e-3)
    # planned to the target at tau, t_go = length / speed <= tau (within the refinement)
    assert np.linalg.norm(plan.goal_m - target_at(3.0 + tau)) <= np.linalg.norm(v) * 2e-3 + 1e-9
    assert plan.t_s == 3.0 and len(plan.waypoints_m) == 2


def test_intercept_behind_a_wall_is_the_least_time():
    d = decompose(_wall(6.0), 1.0, bounds_m=[[0, 0, 0], [24, 20, 10]])
    occupancy = map_from_decomposition(d)
    planner = PathPlanner(FreeSpace.build(d, RADIUS_M), occupancy, RADIUS_M)
    start = np.array([3.0, 15.0, 5.0])
    speed = 8.0

    def target_at(t):
        return np.array([20.0, 16.0 - 0.5 * t, 5.0])

    plan = planner.plan_intercept(start, speed, target_at, 0.0, 30.0)
    assert plan.ok
    assert_free_by_brute_force(plan, d, occupancy, RADIUS_M)
    tau = plan.t_go_s
    assert plan.length_m <= speed * tau + 1e-9
    assert tau > np.linalg.norm(target_at(tau) - start) / speed + 0.1  # the detour counts
    earlier = planner.plan(start, target_at(tau - 0.05))
    assert earlier.length_m > speed * (tau - 0.05)


def test_intercept_beyond_the_horizon_plans_to_the_horizon_point():
    _, planner = _empty()

    def target_at(t):
        return np.array([50.0, 0.0, 10.0]) + np.array([0.0, 1.0, 0.0]) * t

    plan = planner.plan_intercept([-50.0, 0.0, 10.0], 2.0, target_at, 0.0, 10.0)
    assert plan.ok and np.allclose(plan.goal_m, target_at(10.0))
    assert plan.t_go_s == pytest.approx(plan.length_m / 2.0)


def test_blocked_start_and_goal_are_statuses_not_errors():
    d = decompose([Sphere([0.0, 0.0, 5.0], 4.0)], 1.0, bounds_m=[[-15, -15, 0], [15, 15, 10]])
    occupancy = map_from_decomposition(d)
    planner = PathPlanner(FreeSpace.build(d, RADIUS_M), occupancy, RADIUS_M)
    inside, far = np.array([0.0, 0.0, 5.0]), np.array([12.0, 12.0, 5.0])
    assert planner.plan(inside, far).status is PlanStatus.START_BLOCKED
    assert planner.plan(far, inside).status is PlanStatus.GOAL_BLOCKED
    assert planner.plan([np.nan, 0, 0], far).status is PlanStatus.START_BLOCKED
    bad = planner.plan_intercept(inside, 10.0, lambda t: far, 0.0, 10.0)
    assert bad.status is PlanStatus.START_BLOCKED and math.isinf(bad.length_m)
    # near the obstacle (clearance 1 m < R): snapped to free space within 2 R
    near = np.array([6.0, 0.0, 5.0])
    plan = planner.plan(near, far)
    assert plan.ok and planner.free.is_free(plan.waypoints_m[:1])[0]
    assert np.linalg.norm(plan.waypoints_m[0] - near) <= 2 * RADIUS_M
    assert_free_by_brute_force(plan, d, occupancy, RADIUS_M)


def test_a_goal_just_outside_the_map_snaps_to_a_big_cell():
    _, planner = _empty()
    plan = planner.plan([0.0, 0.0, 10.0], [61.0, 0.0, 10.0])  # 1 m beyond x = 60
    assert plan.ok and plan.goal_m[0] == pytest.approx(60.0, abs=1e-3)
    cell = planner.free.locate(plan.goal_m[None])[0]
    assert np.linalg.norm(planner.free.hi_m[cell] - planner.free.lo_m[cell]) > 4.0  # big
    assert planner.plan([0.0, 0.0, 10.0], [64.0, 0.0, 10.0]).status is PlanStatus.GOAL_BLOCKED


def test_planner_radius_must_fit_the_free_space():
    _, planner = _empty()
    with pytest.raises(ValueError, match="radius"):
        PathPlanner(planner.free, planner.occupancy, RADIUS_M + 0.1)
    with pytest.raises(ValueError, match="method"):
        PathPlanner(planner.free, planner.occupancy, RADIUS_M, method="bfs")


def test_lookahead_and_remaining_along_the_path():
    w = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 10.0, 0.0]])
    plan = Plan(PlanStatus.OK, w, w[-1], 20.0, 0.0)
    assert np.allclose(plan.lookahead_point(np.array([4.0, 1.0, 0.0]), 3.0), [7, 0, 0])
    assert np.allclose(plan.lookahead_point(np.array([4.0, 1.0, 0.0]), 8.0), [10, 2, 0])
    assert np.allclose(plan.lookahead_point(np.array([0.0, 0.0, 0.0]), 99.0), w[-1])
    assert plan.remaining_m(np.array([4.0, -1.0, 0.0])) == pytest.approx(16.0)
    assert plan.remaining_m(np.array([11.0, 9.0, 0.0])) == pytest.approx(1.0)
