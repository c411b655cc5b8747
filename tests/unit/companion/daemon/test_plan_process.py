"""The daemon's planner process (companion/daemon/plan_process.py): a real child process
(a fresh interpreter) building the real map and free space of a mission, planning round its wall
when asked; the latest request wins, the loop never waits, a planner failure is
counted, the plans are those of the in-process re-planner, and it stops when closed."""

from __future__ import annotations

import itertools
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers.paths import ROOT

from companion.daemon.plan_process import PlannerSetup, PlanProcess, build_replanner
from companion.daemon.plan_worker import PlanRequest, PlanWorker
from companion.mission.loader import load_mission, parse_mission_text
from companion.navigation.path_mode import NavMode
from estimation.target_estimate import TargetEstimate
from obstacles.brute_force import capsule_hits
from obstacles.occupancy import mission_map
from obstacles.planner import PlanStatus

MISSIONS = ROOT / "config" / "missions"
WAIT_S = 120.0  # generous on a loaded machine (start + map + free space: ~2 s idle)
MISSION = """
name: wall
sample_time: 0.05
vehicles:
  - name: chaser
    position: [0, 0, 15]
    speed: 10
    radius: 0.5
    limits: {v_min: 0.5, v_max: 10, M1: 1.0, M2: 1.0}
target:
  position: [40, 0, 15]
  speed: 0
obstacles:
  - box: {center: [20, 0, 15], size: [2, 30, 30]}
map:
  resolution: 1.0
  safety_margin: 1.0
  bounds: [[-5, -25, 0], [45, 25, 35]]
"""


def _setup(**planner: object) -> PlannerSetup:
    keys = ", ".join(f"{k}: {v}" for k, v in planner.items())
    text = MISSION + f"  planner: {{{keys}}}\n" if planner else MISSION
    return PlannerSetup.of(parse_mission_text(text, "<test:wall>"), 0)


@pytest.mark.parametrize("path", sorted(MISSIONS.rglob("*.yaml")),
                         ids=lambda p: str(p.relative_to(MISSIONS)))
def test_every_repository_mission_gives_a_setup_that_pickles(path: Path) -> None:
    """What the daemon hands its planner process: any mission's (Example 4's vehicle
    holds compiled LOS expressions, which do not pickle: its guidance block is left
    out; the planner never reads it)."""
    m = load_mission(path)
    for i in range(len(m.vehicles)):
        setup = pickle.loads(pickle.dumps(PlannerSetup.of(m, i)))
        assert setup.vehicle.radius_m == m.vehicles[i].radius_m
        assert setup.vehicle.limits == m.vehicles[i].limits
        assert len(setup.obstacles) == len(m.obstacles)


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


def _started(setup: PlannerSetup | None = None, budget_s: float | None = None) -> PlanProcess:
    w = PlanProcess(setup or _setup(), period_s=0.5, budget_s=budget_s)
    w.start()
    assert w.wait_ready(WAIT_S), w.stats.last_error
    return w


def test_a_posted_request_becomes_the_same_plan_as_in_process() -> None:
    """The child's plan goes round the wall (every segment free by brute force) and is
    the in-process re-planner's plan for the same request, waypoint for waypoint."""
    w = _started()
    try:
        assert w.alive and w.child_pid != os.getpid()
        assert w.latest() is None
        req = _request(0.0, [0.0, 0.0, 15.0], [40.0, 0.0, 15.0])
        w.post(req)
        assert _wait_for(lambda: w.latest() is not None)
        plan = w.latest()
        assert plan is not None and plan.status == PlanStatus.OK
        assert len(plan.waypoints_m) >= 3  # the straight line is blocked: it goes round
        occ = mission_map(w.setup.obstacles, w.setup.map)
        assert occ is not None
        for a, b in itertools.pairwise(plan.waypoints_m):
            assert not capsule_hits(a, b, 1.5 - 1e-6, occ.occupied_boxes)
        local = build_replanner(w.setup)
        assert local is not None
        same = local.replan(req.t_s, req.p_V, req.estimate)
        np.testing.assert_allclose(plan.waypoints_m, same.waypoints_m)
        assert w.stats.plans == 1 and w.stats.errors == 0
    finally:
        t0 = time.monotonic()
        w.close(timeout_s=5.0)
    assert not w.alive and time.monotonic() - t0 < 15.0  # asked, joined, else terminated


def test_post_never_waits_and_the_latest_request_wins() -> None:
    w = _started()
    try:
        t0 = time.perf_counter()
        for k in range(200):
            w.post(_request(0.0, [0.0, float(k % 5), 15.0], [40.0, 0.0, 15.0]))
        posting_s = time.perf_counter() - t0
        assert _wait_for(lambda: w.stats.plans >= 1)
        assert posting_s < 200 * min(w.stats.times_s)
        # a request a re-planning period later, from elsewhere: planned from there
        w.post(_request(1.0, [0.0, 10.0, 20.0], [40.0, 0.0, 15.0]))
        assert _wait_for(lambda: (p := w.latest()) is not None and p.t_s == 1.0)
        plan = w.latest()
        assert plan is not None
        np.testing.assert_allclose(plan.waypoints_m[0], [0.0, 10.0, 20.0], atol=1.0)
        # at most the first and the last of the 200 were planned
        assert w.stats.plans <= 3
    finally:
        w.close()


def test_planning_now_while_building_and_while_a_request_is_in_flight() -> None:
    """What a lock-step clock reads (tests/e2e/virtual_clock.py): true from start until
    ready, true while a request is in the child, false when idle and after close."""
    assert not PlanWorker.planning_now()
    w = PlanProcess(_setup(), period_s=0.5)
    w.start()
    try:
        assert PlanWorker.planning_now() or w.ready
        assert w.wait_ready(WAIT_S)
        assert _wait_for(lambda: not PlanWorker.planning_now())
        w.post(_request(0.0, [0.0, 0.0, 15.0], [40.0, 0.0, 15.0]))
        assert PlanWorker.planning_now() or w.latest() is not None
        assert _wait_for(lambda: w.latest() is not None)
        assert _wait_for(lambda: not PlanWorker.planning_now())
    finally:
        w.close()
    assert not PlanWorker.planning_now()


def test_a_planner_failure_is_counted_and_the_child_goes_on() -> None:
    w = _started()
    try:
        w.post(_request(0.0, [0.0, 0.0], [40.0, 0.0, 15.0]))  # a 2-D position: raises
        assert _wait_for(lambda: w.stats.errors >= 1)
        assert w.latest() is None and w.alive
        w.post(_request(5.0, [0.0, 0.0, 15.0], [40.0, 0.0, 15.0]))
        assert _wait_for(lambda: (p := w.latest()) is not None and p.t_s == 5.0)
    finally:
        w.close()
    assert w.stats.errors == 1 and w.stats.plans == 1
    assert w.stats.last_error is not None and w.stats.last_error.startswith("ValueError")


def test_a_disabled_planner_settles_at_once_not_ready() -> None:
    """A setup the child cannot plan with is said at once (not after the ready bound)."""
    w = PlanProcess(_setup(enabled="false"), period_s=0.5)
    w.start()
    try:
        t0 = time.monotonic()
        assert not w.wait_ready(WAIT_S)
        assert time.monotonic() - t0 < WAIT_S
        assert w.settled and not w.ready and w.stats.errors == 1
        assert "no planner" in str(w.stats.last_error)
        w.post(_request(0.0, [0.0, 0.0, 15.0], [40.0, 0.0, 15.0]))  # kept, never sent
        assert w.latest() is None
    finally:
        w.close()
    assert not w.alive and not PlanWorker.planning_now()


def test_a_killed_child_is_one_error_and_the_flight_goes_on() -> None:
    w = _started()
    try:
        assert w.child_pid is not None
        os.kill(w.child_pid, signal.SIGKILL)
        assert _wait_for(lambda: w.stats.errors >= 1)
        assert _wait_for(lambda: not w.alive)  # the pipe's end may be seen before the exit
        assert w.stats.errors == 1
        w.post(_request(0.0, [0.0, 0.0, 15.0], [40.0, 0.0, 15.0]))  # never waits
        assert w.latest() is None
    finally:
        w.close()
    assert not PlanWorker.planning_now()


def test_a_script_without_a_main_guard_is_not_run_again_in_the_child(tmp_path: Path) -> None:
    """multiprocessing's spawn would re-import the caller's main script in the child (a
    second companion, from a script that calls run_companion unguarded): the planner
    process is a fresh interpreter that imports only the planner."""
    mission = tmp_path / "wall.yaml"
    mission.write_text(MISSION)
    script = tmp_path / "unguarded.py"
    script.write_text(
        "from companion.daemon.plan_process import PlannerSetup, PlanProcess\n"
        "from companion.mission.loader import load_mission\n"
        "print('top level ran', flush=True)\n"
        f"w = PlanProcess(PlannerSetup.of(load_mission({str(mission)!r}), 0), 0.5)\n"
        "w.start()\n"
        "print('ready', w.wait_ready(120.0), flush=True)\n"
        "w.close()\n")
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("top level ran") == 1, proc.stdout
    assert "ready True" in proc.stdout and "Traceback" not in proc.stderr
