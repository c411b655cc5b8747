"""The daemon's global planner, off the control loop (docs/spec/guidance-math.md §14).

The offline simulator calls its :class:`~companion.navigation.planning.Replanner`
synchronously, between two steps; a plan there costs simulated time only. In the daemon
a plan may take tens to hundreds of milliseconds (a search over the free-cell graph and
its FCL-checked shortening), longer than a loop period at 50 or 100 Hz, so the
:class:`PlanWorker` runs the re-planner in its own thread:

* The loop, after each guided step, :meth:`PlanWorker.post`\\ s what the next plan
  needs (engagement time, vehicle position, target estimate, the step's mode). A post
  replaces any request not yet taken (the latest wins) and never waits: a lock held for
  a few assignments, the worker is woken through a condition variable.
* The worker takes the request, asks the re-planner whether a plan is due and wanted
  (its own rules: the re-planning period, the vehicle straying from the path, the
  segment to the goal blocked) and plans. The finished plan replaces :attr:`latest`
  under the same lock. The loop reads :meth:`latest` on each step and never waits for
  a plan; a step whose plan is absent or stale brakes (the step's rule, not this
  module's).
* Its own map: the re-planner's FCL queries (segment checks, the intercept search) run
  on an :class:`~obstacles.occupancy.OccupancyMap` built for the worker alone, because
  the FCL maps are not thread-safe and the loop's guard uses its own map at the same
  time. The free space (built once, read only) is shared.
* Its own budget: ``budget_s`` (default the re-planning period). A plan that takes
  longer is counted (``late``) and still used; a search cannot be interrupted midway,
  and the step's staleness rule (3 periods) is what keeps a late plan from being
  followed blind. An exception in the planner is counted (``errors``, the last message
  kept) and the worker carries on: a flight is never ended by its planner.
* Bounded: the worker waits at most ``WAIT_S`` for a request before checking whether it
  was asked to stop; :meth:`close` waits at most its ``timeout_s`` for the thread (a
  daemon thread: a plan still running cannot keep the process alive).

The thread holds the GIL while Python runs in the planner; the interpreter's switch
interval bounds how long the loop can be kept waiting for it
(``sys.getswitchinterval()``, 5 ms by default). :func:`PlanWorker.start` lowers it to
``SWITCH_INTERVAL_S`` for the process, the daemon's only other thread being the event
loop.
"""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from companion.navigation.path_mode import NavMode
from companion.navigation.planning import Replanner
from estimation.target_estimate import TargetEstimate
from obstacles.planner import Plan

__all__ = ["SWITCH_INTERVAL_S", "WAIT_S", "PlanRequest", "PlanStats", "PlanWorker", "serve"]

WAIT_S = 0.2  # the worker's longest wait for a request before it checks for a stop
SWITCH_INTERVAL_S = 0.001  # the interpreter's thread switch interval while planning
_MAX_TIMES = 4096  # planning times kept for the report's percentiles (oldest dropped)


@dataclass(frozen=True)
class PlanRequest:
    """What one plan needs, as the loop saw it after a step."""

    t_s: float  # engagement time
    p_V: np.ndarray  # vehicle position, ENU m
    estimate: TargetEstimate
    prev_mode: NavMode  # the mode of the step just flown


@dataclass
class PlanStats:
    """The worker's counters, read by the run report."""

    plans: int = 0  # plans made
    late: int = 0  # plans that took longer than the budget
    errors: int = 0  # planner exceptions (the worker carried on)
    last_error: str | None = None
    times_s: list[float] = field(default_factory=list)  # the last _MAX_TIMES plans' cost

    def error(self, message: str) -> None:
        """A planner failure, counted; its message kept."""
        self.errors += 1
        self.last_error = message

    def record(self, dt_s: float, budget_s: float) -> None:
        self.plans += 1
        self.late += dt_s > budget_s
        self.times_s.append(dt_s)
        if len(self.times_s) > _MAX_TIMES:
            del self.times_s[: len(self.times_s) - _MAX_TIMES]

    def summary(self) -> dict:
        """The planner's part of the run summary (times in ms)."""
        t = np.array(self.times_s) * 1e3 if self.times_s else None
        return {
            "plans": self.plans,
            "late": self.late,
            "errors": self.errors,
            "last_error": self.last_error,
            "time_ms": {
                "p50": None if t is None else round(float(np.percentile(t, 50)), 3),
                "p99": None if t is None else round(float(np.percentile(t, 99)), 3),
                "max": None if t is None else round(float(t.max()), 3),
            },
        }


class PlanWorker:
    """A :class:`Replanner` in a thread (module notes); ``budget_s`` default: its period.

    :meth:`planning_now` says whether any worker of the process is planning at this
    moment: a lock-step clock (the in-process end-to-end flights) lets real time pass
    while one is, so that a plan costs the flight what it costs on real time."""

    _planning = 0  # workers of this process inside a plan
    _planning_lock = threading.Lock()

    @classmethod
    def planning_now(cls) -> bool:
        return cls._planning > 0

    @classmethod
    def mark_planning(cls, delta: int) -> None:
        """A plan of this process started (+1) or ended (-1): the thread's, or one in
        flight to the planner process (companion/daemon/plan_process.py)."""
        with cls._planning_lock:
            cls._planning += delta

    def __init__(self, replanner: Replanner, budget_s: float | None = None) -> None:
        self.replanner = replanner
        self.budget_s = replanner.period_s if budget_s is None else budget_s
        self.stats = PlanStats()
        self._cv = threading.Condition()
        self._pending: PlanRequest | None = None
        self._latest: Plan | None = None
        self._stopping = False
        self._thread = threading.Thread(target=self._run, name="parnav-planner", daemon=True)

    def start(self) -> None:
        if sys.getswitchinterval() > SWITCH_INTERVAL_S:
            sys.setswitchinterval(SWITCH_INTERVAL_S)
        self._thread.start()

    def post(self, request: PlanRequest) -> None:
        """Hand the worker the latest request (replacing one not yet taken); never waits
        for a plan."""
        with self._cv:
            self._pending = request
            self._cv.notify()

    def latest(self) -> Plan | None:
        """The newest finished plan (None before the first)."""
        with self._cv:
            return self._latest

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def close(self, timeout_s: float = 2.0) -> None:
        """Ask the worker to stop and wait at most ``timeout_s`` for it."""
        with self._cv:
            self._stopping = True
            self._cv.notify()
        if self._thread.is_alive():
            self._thread.join(timeout_s)

    def _take(self) -> PlanRequest | None:
        with self._cv:
            if self._pending is None and not self._stopping:
                self._cv.wait(WAIT_S)
            request, self._pending = self._pending, None
            return None if self._stopping else request

    def _run(self) -> None:
        while not self._stopping:
            request = self._take()
            if request is not None:
                self._serve(request)

    def _serve(self, req: PlanRequest) -> None:
        """Plan for ``req`` if the re-planner says a plan is due and wanted."""
        PlanWorker.mark_planning(+1)
        try:
            plan, dt_s, error = serve(self.replanner, req)
        finally:
            PlanWorker.mark_planning(-1)
        if error is not None:
            self.stats.error(error)
        elif plan is not None:
            self.stats.record(dt_s, self.budget_s)
            with self._cv:
                self._latest = plan


def serve(rp: Replanner, req: PlanRequest) -> tuple[Plan | None, float, str | None]:
    """One request, as the thread and the planner process both answer it: ``(plan,
    seconds, None)``, the plan None when the re-planner said none was due or wanted, or
    ``(None, seconds, message)`` when the planner raised (a flight is never ended by
    its planner)."""
    t0 = time.perf_counter()
    try:
        if not (rp.due(req.t_s, req.p_V)
                and rp.wanted(req.t_s, req.p_V, req.estimate.p_m, req.prev_mode)):
            return None, time.perf_counter() - t0, None
        plan = rp.replan(req.t_s, req.p_V, req.estimate)
    except Exception as exc:
        return None, time.perf_counter() - t0, f"{type(exc).__name__}: {exc}"
    return plan, time.perf_counter() - t0, None
