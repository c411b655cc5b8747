"""The daemon's planner thread (companion/daemon/plan_worker.py) with the real planner
over the real free space of a wall: it plans when asked, the latest request wins, the
loop never waits, a planner failure is counted, and it stops when closed."""

from __future__ import annotations

import itertools
import threading
import time

import numpy as np
import pytest

from companion.daemon.plan_worker import PlanRequest, PlanWorker
from companion.mission.model import PlannerSpec
from companion.navigation.path_mode import NavMode
from companion.navigation.planning import Replanner
from estimation.target_estimate import TargetEstimate
from obstacles.brute_force import capsule_hits
from obstacles.free_space import FreeSpace
from obstacles.occupancy import build_map
from obstacles.planner import PathPlanner, PlanStatus
from obstacles.primitives import Box

R = 1.5
WALL = build_map([Box(np.array([20.0, 0.0, 15.0]), np.array([2.0, 30.0, 30.0]))], 1.0,
                 bounds_m=np.array([[-5.0, -25.0, 0.0], [45.0, 25.0, 35.0]]))
FREE = FreeSpace.build(WALL.decomposition, R)
WAIT_S = 60.0  # a generous bound on a loaded machine (a plan takes milliseconds idle)


def _worker(budget_s: float | None = None) -> PlanWorker:
    rp = Replanner(PathPlanner(FREE, WALL, R), PlannerSpec(), speed_m_s=10.0, radius_m=R)
    return PlanWorker(rp, budget_s)


def _request(t_s: float, p_V: list[float], target: list[float]) -> PlanRequest:
    est = TargetEstimate(t_s, np.array(target, dtype=float), np.zeros(3), np.zeros(3), None)
    return PlanRequest(t_s, np.array(p_V, dtype=float), est, NavMode.PARALLEL)


def _wait_for(cond, timeout_s: float = WAIT_S) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def test_a_posted_request_becomes_a_plan_round_the_wall() -> None:
    w = _worker()
    w.start()
    try:
        assert w.latest() is None
        w.post(_request(0.0, [0.0, 0.0, 15.0], [40.0, 0.0, 15.0]))
        assert _wait_for(lambda: w.latest() is not None)
        plan = w.latest()
        assert plan is not None and plan.status == PlanStatus.OK
        pts = plan.waypoints_m
        assert len(pts) >= 3  # the straight line is blocked: it goes round
        for a, b in itertools.pairwise(pts):
            assert not capsule_hits(a, b, R - 1e-6, WALL.occupied_boxes)
        assert w.stats.plans == 1 and w.stats.errors == 0
    finally:
        w.close()
    assert not w.alive


def test_post_never_waits_and_the_latest_request_wins() -> None:
    """Posts while the worker plans return at once; the requests not taken are
    replaced, so the next plan is for the last one."""
    w = _worker()
    w.start()
    try:
        t0 = time.perf_counter()
        for k in range(200):
            w.post(_request(0.0, [0.0, float(k % 5), 15.0], [40.0, 0.0, 15.0]))
        posting_s = time.perf_counter() - t0
        assert _wait_for(lambda: w.stats.plans >= 1)
        # 200 posts cost far less than one plan would if post waited for it
        assert posting_s < 200 * min(w.stats.times_s)
        # a request a re-planning period later, from elsewhere: planned from there
        w.post(_request(1.0, [0.0, 10.0, 20.0], [40.0, 0.0, 15.0]))
        assert _wait_for(lambda: (p := w.latest()) is not None and p.t_s == 1.0)
        plan = w.latest()
        assert plan is not None
        np.testing.assert_allclose(plan.waypoints_m[0], [0.0, 10.0, 20.0], atol=1.0)
    finally:
        w.close()


def test_a_planner_failure_is_counted_and_the_worker_goes_on() -> None:
    """A request the planner cannot take (a 2-D position) makes it raise; the worker
    counts it, keeps the message, and plans the next good request."""
    w = _worker()
    w.start()
    try:
        w.post(_request(0.0, [0.0, 0.0], [40.0, 0.0, 15.0]))
        assert _wait_for(lambda: w.stats.errors >= 1)
        assert w.latest() is None and w.alive
        w.post(_request(5.0, [0.0, 0.0, 15.0], [40.0, 0.0, 15.0]))
        assert _wait_for(lambda: (p := w.latest()) is not None and p.t_s == 5.0)
    finally:
        w.close()
    assert w.stats.errors == 1 and w.stats.plans == 1
    assert w.stats.last_error is not None and w.stats.last_error.startswith("ValueError")


def test_close_stops_an_idle_worker_within_its_wait_bound() -> None:
    w = _worker()
    w.start()
    t0 = time.monotonic()
    w.close(timeout_s=5.0)
    assert not w.alive and time.monotonic() - t0 < 5.0
    assert "parnav-planner" not in [t.name for t in threading.enumerate()]


def test_a_plan_over_budget_is_counted_late() -> None:
    w = _worker(budget_s=0.0)  # every plan takes longer than nothing
    w.start()
    try:
        w.post(_request(0.0, [0.0, 0.0, 15.0], [40.0, 0.0, 15.0]))
        assert _wait_for(lambda: w.stats.plans >= 1)
    finally:
        w.close()
    assert w.stats.late == w.stats.plans >= 1
    s = w.stats.summary()
    assert s["plans"] == w.stats.plans and s["time_ms"]["p99"] >= s["time_ms"]["p50"] > 0


def test_an_estimate_on_another_clock_is_refused_not_extrapolated() -> None:
    """The plan's time and the estimate's stamp are both engagement time. An estimate
    stamped on the loop's monotonic clock (hours away) would extrapolate a moving
    target by hours and plan to a corner of the map: the re-planner refuses it."""
    rp = Replanner(PathPlanner(FREE, WALL, R), PlannerSpec(), speed_m_s=10.0, radius_m=R)
    moving = TargetEstimate(3_600.0, np.array([40.0, 0.0, 15.0]), np.array([0.0, 2.0, 0.0]),
                            np.zeros(3), None)
    with pytest.raises(ValueError, match="engagement time"):
        rp.replan(1.0, np.array([0.0, 0.0, 15.0]), moving)
    assert rp.plan is None and rp.plans == 0


def test_a_moving_target_is_planned_to_on_its_predicted_track() -> None:
    """The goal is where the target will be when the vehicle gets there: on its track
    (constant velocity here), ``t_go`` along it, not where it is now."""
    rp = Replanner(PathPlanner(FREE, WALL, R), PlannerSpec(), speed_m_s=10.0, radius_m=R)
    v = np.array([0.0, 2.0, 0.0])
    est = TargetEstimate(4.0, np.array([40.0, 0.0, 15.0]), v, np.zeros(3), None)
    plan = rp.replan(4.0, np.array([0.0, 0.0, 15.0]), est)
    assert plan.status == PlanStatus.OK
    on_track = est.p_m + v * plan.t_go_s
    assert np.linalg.norm(plan.goal_m - on_track) < 0.5 + 2.0 * 0.5  # a sample's step
    assert plan.goal_m[1] > 4.0  # it moved on: 2 m/s for over 4 s of flight
