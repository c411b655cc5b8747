"""Synchronous arrival over MAVLink: one companion per vehicle, planning together.

Each companion flies one vehicle of the mission (``RunConfig.vehicle_index``) and hears
the other vehicles' GLOBAL_POSITION_INT on its target link (:mod:`sitl_harness.fleet`
forwards them; a MAVLink router or a ground station does the same in the field). Every
step it runs the same planner as the offline simulator
(:class:`guidance.arrival.SynchronousPlanner`) over itself and its fresh peers, with
its own target estimate and each peer's limits and law from the shared mission file,
and flies its own speed of the plan. All companions compute the same plan from
(nearly) the same data, so no extra message is needed: the common time is agreed by
computing it, not by negotiating it.

A peer counts while its state is fresher than ``PEER_STALE_S``, while it flies (an
engaged vehicle never flies slower than its ``v_min``; one hovering below half of it
has stopped: intercepted, failed safe, or handed to its pilot) and until it has come
within ``capture_radius + PEER_DONE_MARGIN_M`` (+ 3 sigma of the target estimate) of
the target (it intercepted: it no longer sets the common time). Without fresh peers
the vehicle flies as if alone.
Pure and synchronous: the daemon calls :meth:`FleetArrival.speed` from its step.
"""

from __future__ import annotations

import numpy as np

from companion.mission.model import Mission
from companion.navigation.step import NavParams, arrival_entry, nav_params
from estimation.target_estimate import TargetEstimate
from guidance.arrival import SynchronousPlanner
from guidance.limits import FlightState

PEER_STALE_S = 1.0
PEER_DONE_MARGIN_M = 1.0


class FleetArrival:
    def __init__(self, mission: Mission, self_index: int, period_s: float) -> None:
        ids = mission.vehicle_system_ids()
        self.self_index = self_index
        self.peer_index = {ids[j]: j for j in range(len(ids)) if j != self_index}
        self.peer_params: dict[int, NavParams] = {
            j: nav_params(mission.vehicles[j], period_s) for j in self.peer_index.values()}
        self.done_range_m = mission.capture_radius_m + PEER_DONE_MARGIN_M
        self.planner = SynchronousPlanner()
        self.finished: set[int] = set()
        self.planned_steps = 0
        self.last_peers = 0

    @property
    def peer_system_ids(self) -> tuple[int, ...]:
        return tuple(self.peer_index)

    def speed(self, k: int, t_s: float, now_s: float, p_V: np.ndarray, flight: FlightState,
              target: TargetEstimate, params: NavParams, peers: dict) -> float | None:
        """This vehicle's commanded speed for a common arrival, or None (no fresh peer:
        fly the mission speed). ``peers``: system id -> latest state (position and
        velocity ENU, ``arrival_s`` on the loop clock ``now_s``)."""
        keys, entries = [self.self_index], [
            arrival_entry(k, t_s, p_V, flight, target, params)]
        for sys_id, state in peers.items():
            j = self.peer_index.get(sys_id)
            if j is None or j in self.finished or state.v_enu_m_s is None:
                continue
            age = now_s - state.arrival_s
            if not 0.0 <= age <= PEER_STALE_S:
                continue
            p = state.p_enu_m + age * state.v_enu_m_s
            sigma = (0.0 if target.P is None
                     else float(np.sqrt(max(np.trace(target.P[:3, :3]), 0.0))))
            if float(np.linalg.norm(p - target.p_m)) <= self.done_range_m + 3.0 * sigma:
                self.finished.add(j)
                continue
            v_min = self.peer_params[j].limits.v_min_m_s
            if float(np.linalg.norm(state.v_enu_m_s)) < 0.5 * v_min:
                continue  # not flying an engagement now
            keys.append(j)
            entries.append(arrival_entry(k, t_s, p, FlightState.from_velocity(state.v_enu_m_s),
                                         target, self.peer_params[j]))
        self.last_peers = len(entries) - 1
        if len(entries) == 1:
            return None
        self.planned_steps += 1
        return self.planner.own_speed(keys, entries)
