"""The daemon's global planner in a process of its own (docs/spec/guidance-math.md §14).

:class:`~companion.daemon.plan_worker.PlanWorker` plans in a thread of the daemon's
process. Python runs one thread at a time (the GIL), so while a plan runs the loop's
every step waits for the interpreter's switch interval: on the companion-loop benchmark
re-planning at 2 Hz doubled the loop's latency p99 (50 Hz: 2.8 -> 6.0 ms). A companion
computer has more than one core; :class:`PlanProcess` puts the planner on another one.
It has the worker's interface (``start``, ``post``, ``latest``, ``stats``, ``close``)
and the same rules:

* **Latest wins, the loop never waits.** :meth:`PlanProcess.post` sends the request to
  the child at once when the child is idle, else keeps it as the pending one (a newer
  post replaces it) and a reader thread sends it when the child answers. One request is
  in flight at a time, so the pipe holds at most one request and one answer.
* **The child builds its own map and re-planner** from a picklable
  :class:`PlannerSetup` (the mission's obstacles, its ``map`` block and the vehicle:
  the mission itself holds compiled expressions, which do not pickle), with the same
  functions as the simulator (:func:`~obstacles.occupancy.mission_map`,
  :func:`~companion.navigation.planning.replanner_from_spec`): the same free space and
  the same plans. It answers every request: the plan, or none when the re-planner said
  no plan was due or wanted, with the plan's cost measured in the child.
* **Counted, never fatal.** An exception in the planner is counted (``errors``, the last
  message kept) and the child carries on; a child that dies or never gets ready is one
  error, and the flight goes on without plans (the step brakes where its line of sight
  is blocked: the step's rule, not this module's).
* **Bounded.** The child waits at most :data:`WAIT_S` for a request before it checks
  that its parent is alive (it exits when the parent is gone or the pipe is closed);
  :meth:`PlanProcess.wait_ready` waits at most its timeout; :meth:`PlanProcess.close`
  asks the child to stop, waits at most its timeout, then terminates it.

Started as a fresh interpreter, ``python -m companion.daemon.plan_child FD``, over a
socket pair (:class:`multiprocessing.connection.Connection` on each end): not forked
(the daemon runs an event loop and threads, whose locks a forked child would inherit),
and not by multiprocessing's ``spawn``, which re-imports the caller's main script in
the child: a script that calls :func:`~companion.daemon.run.run_companion` without an
``if __name__ == "__main__"`` guard would run a second companion there.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
from dataclasses import dataclass, replace
from multiprocessing.connection import Connection
from typing import Any

from companion.daemon.plan_worker import PlanRequest, PlanStats, PlanWorker, serve
from companion.mission.model import GuidanceSpec, MapSpec, Mission, ObstacleSpec, VehicleSpec
from companion.navigation.planning import Replanner, replanner_from_spec
from companion.navigation.world import map_spec
from obstacles.occupancy import mission_map
from obstacles.planner import Plan

__all__ = ["READY_TIMEOUT_S", "WAIT_S", "PlanProcess", "PlannerSetup"]

WAIT_S = 0.2  # the child's and the reader's longest wait before they check for a stop
READY_TIMEOUT_S = 120.0  # imports, the map and the free space (seconds at 1e5 cells)


@dataclass(frozen=True)
class PlannerSetup:
    """What the child needs to build the vehicle's re-planner (all of it pickles).
    Make it with :meth:`of`: the vehicle's ``guidance`` block holds compiled LOS
    expressions (Example 4), which do not pickle and which the planner never reads."""

    obstacles: tuple[ObstacleSpec, ...]
    map: MapSpec
    vehicle: VehicleSpec

    @classmethod
    def of(cls, mission: Mission, vehicle_index: int) -> PlannerSetup:
        """The setup of a mission's vehicle (its ``map`` block: the defaults without one)."""
        vehicle = replace(mission.vehicles[vehicle_index], guidance=GuidanceSpec())
        return cls(tuple(mission.obstacles), map_spec(mission), vehicle)


def build_replanner(setup: PlannerSetup) -> Replanner | None:
    """The re-planner of ``setup`` (None: no map, or the planner disabled)."""
    occ = mission_map(setup.obstacles, setup.map)
    return None if occ is None else replanner_from_spec(setup.map, setup.vehicle, occ)


def child_main(fd: int) -> None:
    """The child (``python -m companion.daemon.plan_child FD``): read the setup, build,
    say ready (or why not), then answer requests until told to stop (``None``), the
    socket closes or the parent is gone. A Ctrl-C at the terminal reaches the whole
    process group: the child leaves it to the daemon, which holds the vehicle first and
    then closes the planner."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent_pid = os.getppid()
    conn = Connection(fd)
    try:
        if not conn.poll(READY_TIMEOUT_S):
            return
        setup = conn.recv()
    except (EOFError, OSError):
        return
    try:
        rp = build_replanner(setup)
    except Exception as exc:
        conn.send(("failed", f"{type(exc).__name__}: {exc}"))
        return
    if rp is None:
        conn.send(("failed", "no planner for this map"))
        return
    conn.send(("ready", None))
    while os.getppid() == parent_pid:
        try:
            if not conn.poll(WAIT_S):
                continue
            req = conn.recv()
        except (EOFError, OSError):
            return
        if req is None:
            return
        conn.send(("answer", serve(rp, req)))


class PlanProcess:
    """The re-planner of ``setup`` in a child process (module notes); ``period_s``: the
    re-planning period, the default ``budget_s``. While a request is in flight,
    :meth:`PlanWorker.planning_now` is true, as for the thread."""

    def __init__(self, setup: PlannerSetup, period_s: float,
                 budget_s: float | None = None) -> None:
        self.setup = setup
        self.budget_s = period_s if budget_s is None else budget_s
        self.stats = PlanStats()
        self._lock = threading.Lock()
        self._latest: Plan | None = None
        self._pending: PlanRequest | None = None
        self._in_flight = False
        self._ready = threading.Event()
        self._settled = threading.Event()  # ready, failed or lost: wait_ready returns
        self._building = False
        self._stopping = False
        self._proc: subprocess.Popen[bytes] | None = None
        ours, theirs = socket.socketpair()
        self._conn = Connection(ours.detach())
        self._child_sock: socket.socket | None = theirs
        self._reader = threading.Thread(target=self._read, name="parnav-planner-reader",
                                        daemon=True)

    def start(self) -> None:
        PlanWorker.mark_planning(+1)  # building: real time passes for a lock-step clock
        self._building = True
        theirs = self._child_sock
        assert theirs is not None, "started twice"
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "companion.daemon.plan_child", str(theirs.fileno())],
                pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL)
        except OSError as exc:
            self._lost(f"the planner process did not start: {exc}")
            return
        finally:
            theirs.close()  # the child's end lives in the child now
            self._child_sock = None
        with contextlib.suppress(OSError, ValueError):
            self._conn.send(self.setup)
        self._reader.start()

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> bool:
        """Wait at most ``timeout_s`` for the child's map and free space; False at once
        when the child failed to build them or died."""
        self._settled.wait(timeout_s)
        return self._ready.is_set()

    @property
    def ready(self) -> bool:
        return self._ready.is_set()

    @property
    def settled(self) -> bool:
        """Ready, or known not to become ready (failed to build, or died)."""
        return self._settled.is_set()

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    @property
    def child_pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    def post(self, request: PlanRequest) -> None:
        """Hand the child the latest request (or keep it pending); never waits."""
        with self._lock:
            if self._in_flight or not self._ready.is_set() or self._stopping:
                self._pending = request
                return
            self._send_locked(request)

    def latest(self) -> Plan | None:
        with self._lock:
            return self._latest

    def close(self, timeout_s: float = 2.0) -> None:
        """Ask the child to stop; wait at most ``timeout_s``, then terminate it."""
        with self._lock:
            self._stopping = True
            self._settle()
            self._end_flight_locked()
        proc = self._proc
        if proc is not None and proc.poll() is None:
            with contextlib.suppress(OSError, ValueError):
                self._conn.send(None)
            try:
                proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                proc.terminate()
                try:
                    proc.wait(timeout_s)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout_s)
        if self._child_sock is not None:  # never started
            self._child_sock.close()
            self._child_sock = None
        if self._reader.is_alive():
            self._reader.join(timeout_s)
        self._conn.close()

    def _send_locked(self, request: PlanRequest) -> None:
        try:
            self._conn.send(request)
        except (OSError, ValueError) as exc:
            self.stats.error(f"send: {type(exc).__name__}: {exc}")
            return
        self._in_flight = True
        PlanWorker.mark_planning(+1)

    def _end_flight_locked(self) -> None:
        """The request in flight (if any) is over: answered, lost or abandoned."""
        if self._in_flight:
            self._in_flight = False
            PlanWorker.mark_planning(-1)

    def _read(self) -> None:
        """The reader thread: the child's answers, until it stops or dies."""
        while not self._stopping:
            try:
                if not self._conn.poll(WAIT_S):
                    if not self.alive:
                        self._lost("the planner process exited")
                        return
                    continue
                answer = self._conn.recv()
            except (EOFError, OSError, ValueError):
                if not self._stopping:
                    self._lost("the planner process closed its pipe")
                return
            self._take(answer)

    def _settle(self) -> None:
        """Ready, failed or lost: the build is over (call with the lock held)."""
        self._settled.set()
        if self._building:
            self._building = False
            PlanWorker.mark_planning(-1)

    def _lost(self, message: str) -> None:
        with self._lock:
            self._settle()
            self.stats.error(message)
            self._end_flight_locked()

    def _take(self, message: tuple[str, Any]) -> None:
        """One message of the child: ``("ready", None)``, ``("failed", why)`` or
        ``("answer", serve's triple)``."""
        kind, body = message
        with self._lock:
            if kind == "ready":
                self._ready.set()
                self._settle()
            elif kind == "failed":
                self.stats.error(f"setup: {body}")
                self._stopping = True
                self._settle()
                return
            else:
                self._end_flight_locked()
                plan, dt_s, error = body
                if error is not None:
                    self.stats.error(error)
                elif plan is not None:
                    self.stats.record(dt_s, self.budget_s)
                    self._latest = plan
            request, self._pending = self._pending, None
            if request is not None and not self._stopping:
                self._send_locked(request)
