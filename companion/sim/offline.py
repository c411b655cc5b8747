"""The offline engagement simulator (``parnav simulate`` / ``compare``).

It flies the SITL harness's vehicle and target models with the same navigation step
as the daemon; only the loop around them is different. Time advances in steps of the
mission's ``sample_time``; every vehicle runs its own step against the shared target,
and stops at capture (detected continuously within the step) or at ``max_time``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from companion.mission.model import Mission
from companion.navigation.navigator import Navigator, make_estimator
from companion.navigation.scenario import (
    check_supported,
    initial_state,
    target_path,
)
from companion.navigation.step import NavStep, arrival_entry, nav_params
from companion.navigation.world import body_contact, guard_for, occupancy_for
from guidance.arrival import SynchronousPlanner
from guidance.intercept import step_approach
from guidance.oracle import oracle_time_piecewise
from sitl_harness.models.measurement import MeasurementModel
from sitl_harness.models.target import TargetTrajectory
from sitl_harness.models.vehicle import VehicleDynamics, VehicleState, advance


@dataclass
class VehicleRun:
    name: str
    law: str
    intercepted: bool = False
    time_s: float | None = None
    miss_distance_m: float = math.inf
    oracle_time_s: float | None = None
    path_length_m: float = 0.0
    collisions: int = 0
    min_clearance_m: float | None = None
    intercept_point_m: np.ndarray | None = None
    infeasible_steps: int = 0
    steps: list[NavStep] = field(default_factory=list)
    guard_actions: dict[str, int] = field(default_factory=dict)
    ended: str | None = None  # a failsafe that ended the run (e.g. "geofence_hold")
    positions_m: list[np.ndarray] = field(default_factory=list)  # true, ENU, one per step + 1

    def summary(self) -> dict:
        """The per-vehicle object of ``docs/spec/cli.md`` (simulate --json)."""
        return {
            "name": self.name,
            "law": self.law,
            "intercepted": self.intercepted,
            "time_s": None if self.time_s is None else round(self.time_s, 6),
            "miss_distance_m": round(self.miss_distance_m, 6),
            "oracle_time_s": None if self.oracle_time_s is None else round(self.oracle_time_s, 6),
            "path_length_m": round(self.path_length_m, 6),
            "collisions": self.collisions,
            "min_clearance_m": self.min_clearance_m,
            **({} if self.ended is None else {"failsafe": self.ended}),
        }

    @property
    def time_over_oracle(self) -> float | None:
        if self.time_s is None or not self.oracle_time_s:
            return None
        return self.time_s / self.oracle_time_s


@dataclass
class SimulationResult:
    mission: Mission
    law: str
    vehicles: list[VehicleRun]
    target: TargetTrajectory
    n_steps: int  # steps flown by the longest-running vehicle

    def summary(self) -> dict:
        return {
            "mission": self.mission.name,
            "law": self.law,
            "sample_time_s": self.mission.sample_time_s,
            "vehicles": [v.summary() for v in self.vehicles],
        }


def simulate(mission: Mission, law: str | None = None, record: bool = True,
             estimator: str = "auto", occupancy=None) -> SimulationResult:
    """Run the whole engagement; ``law`` overrides every vehicle's guidance law;
    ``estimator`` chooses what guidance is fed
    (:func:`companion.navigation.navigator.make_estimator`);
    ``occupancy``: a prebuilt map of the mission's obstacles (default: built here)."""
    check_supported(mission)
    Ts = mission.sample_time_s
    R = mission.capture_radius_m
    K, traj, p_G = target_path(mission)

    runs: list[VehicleRun] = []
    states: list[VehicleState] = []
    navigators: list[Navigator] = []
    dyns = []
    occ = occupancy_for(mission) if occupancy is None else occupancy
    for v in mission.vehicles:
        fence = None if mission.geofence is None else mission.geofence.bounds_m
        p = nav_params(v, Ts, law, guard=guard_for(mission, v, occ), fence_m=fence,
                       los_covariance=record)
        navigators.append(Navigator(p, make_estimator(mission.target.measurement, exact=True,
                                                         kind=estimator)))
        dyns.append(VehicleDynamics(v.limits, v.dynamics.time_constant_s,
                                    v.dynamics.max_accel_m_s2))
        states.append(initial_state(v, p_G[0]))
        run = VehicleRun(name=v.name, law=p.law.name)
        if occ is not None:
            run.min_clearance_m = body_contact(occ, v.radius_m, v.position_m, v.position_m)[1]
        run.oracle_time_s = oracle_time_piecewise(
            p_G, Ts, v.position_m, v.limits.v_max_m_s, R, mission.max_time_s)
        run.positions_m.append(v.position_m.copy())
        d0 = float(np.linalg.norm(p_G[0] - v.position_m))
        run.miss_distance_m = d0
        if d0 <= R:
            run.intercepted, run.time_s = True, 0.0
            run.intercept_point_m = v.position_m.copy()
        runs.append(run)

    # the same measurement model as the SITL target publisher: rate, noise, dropouts
    sensor = MeasurementModel(mission.target.measurement, traj)
    planner = SynchronousPlanner() if mission.arrival == "synchronous" else None
    last_sample = -1
    n_flown = 0
    for k in range(K):
        active = [i for i, r in enumerate(runs) if not r.intercepted and r.ended is None]
        if not active:
            break
        t = k * Ts
        v_G = (p_G[k + 1] - p_G[k]) / Ts
        dt = min(Ts, mission.max_time_s - t)
        n_flown = k + 1
        # every sample taken since the last step, in order (None inside a dropout)
        n_now = sensor.index_at(t)
        samples = [m for n in range(last_sample + 1, n_now + 1)
                   if (m := sensor.measure(n)) is not None]
        last_sample = max(last_sample, n_now)
        estimates = {}
        for i in active:
            for sample in samples:
                navigators[i].measure(sample.t_s, sample.p_enu_m, sample.v_enu_m_s,
                                      sample.position_cov_diag_m2)
            estimates[i] = navigators[i].estimate_at(t)
        speeds = (synchronous_speeds(planner, k, t, states, navigators, estimates)
                  if planner is not None else {})
        for i in active:
            run, state, nav, estimate = runs[i], states[i], navigators[i], estimates[i]
            if estimate is None:  # nothing seen yet: fly on as before
                new_state = advance(state, state.flight.velocity, dt, dyns[i])
            else:
                step = nav.step(k, t, state.p_m, state.flight, estimate, state.v_m_s,
                                speeds.get(i))
                new_state = advance(state, step.v_setpoint, dt, dyns[i])
                run.infeasible_steps += not step.feasible
                if step.geofence:  # the fence action ends this vehicle's engagement
                    run.ended = f"geofence_{mission.geofence.action}"
                if step.guard_action != "none":
                    run.guard_actions[step.guard_action] = (
                        run.guard_actions.get(step.guard_action, 0) + 1)
                if record:
                    run.steps.append(step)
            p_G_end = p_G[k] + dt * v_G
            approach = step_approach(p_G[k] - state.p_m, p_G_end - new_state.p_m, dt, R)
            run.miss_distance_m = min(run.miss_distance_m, approach.closest_m)
            if approach.capture_s is not None:
                s = approach.capture_s
                frac = s / dt
                p_hit = state.p_m + frac * (new_state.p_m - state.p_m)
                run.path_length_m += float(np.linalg.norm(p_hit - state.p_m))
                run.intercepted, run.time_s = True, t + s
                run.intercept_point_m = p_hit
                run.positions_m.append(p_hit)
            else:
                run.path_length_m += float(np.linalg.norm(new_state.p_m - state.p_m))
                run.positions_m.append(new_state.p_m.copy())
            if occ is not None:
                _contact(run, occ, mission.vehicles[i].radius_m, state.p_m, run.positions_m[-1])
            states[i] = new_state
    label = law or _common_law(runs)
    return SimulationResult(mission, label, runs, traj, n_flown)


def synchronous_speeds(planner: SynchronousPlanner, k: int, t_s: float,
                       states: list[VehicleState], navigators: list[Navigator],
                       estimates: dict) -> dict[int, float]:
    """This step's commanded speed per vehicle for a common arrival
    (:class:`guidance.arrival.SynchronousPlanner`, re-planned from the current
    estimates); vehicles with no estimate yet are left out."""
    ids = [i for i, est in estimates.items() if est is not None]
    plan = planner.plan(ids, [arrival_entry(k, t_s, states[i].p_m, states[i].flight,
                                            estimates[i], navigators[i].params)
                              for i in ids])
    return dict(zip(ids, plan.speeds_m_s, strict=True))


def _contact(run: VehicleRun, occ, radius_m: float, p0: np.ndarray, p1: np.ndarray) -> None:
    """Collisions (docs/spec/cli.md: steps whose true swept body touched an occupied cell) and
    minimum clearance (body surface to the nearest occupied cell, m)."""
    hit, c = body_contact(occ, radius_m, p0, p1)
    run.collisions += hit
    if run.min_clearance_m is None or c < run.min_clearance_m:
        run.min_clearance_m = c


def _common_law(runs: list[VehicleRun]) -> str:
    laws = {r.law for r in runs}
    return laws.pop() if len(laws) == 1 else "mixed"
