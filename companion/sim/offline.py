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

from companion.mission.model import Mission, VehicleSpec
from companion.navigation.navigator import Navigator, make_estimator
from companion.navigation.outcomes import Failsafe, geofence_failsafe
from companion.navigation.path_mode import NavMode
from companion.navigation.planning import (
    FreeSpaceCache,
    Replanner,
    planning_rule,
    replanner_for,
)
from companion.navigation.scenario import (
    check_supported,
    initial_state,
    target_path,
)
from companion.navigation.scoring import EngagementScore
from companion.navigation.step import NavStep, arrival_entry, nav_params
from companion.navigation.world import guard_for, map_spec, occupancy_for
from estimation.target_estimate import TargetEstimate
from guidance.arrival import SynchronousPlanner
from guidance.oracle import oracle_time_piecewise
from obstacles.avoidance import GuardAction
from obstacles.geodesic import geodesic_field, oracle_obstacles_time
from obstacles.occupancy import OccupancyMap
from obstacles.planner import Plan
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
    ended: Failsafe | None = None  # a failsafe that ended the run (e.g. "geofence_hold")
    positions_m: list[np.ndarray] = field(default_factory=list)  # true, ENU, one per step + 1
    # the least time of the geodesic oracle over free space (obstacles.geodesic), or None
    oracle_obstacles_time_s: float | None = None
    nav_modes: dict[str, int] = field(default_factory=dict)  # steps per NavMode value
    plans: int = 0  # global plans made (docs/spec/guidance-math.md §14)
    plan_history: list[Plan] = field(default_factory=list)  # every plan made (with record)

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
            "oracle_obstacles_time_s": None if self.oracle_obstacles_time_s is None
            else round(self.oracle_obstacles_time_s, 6),
            "nav_modes": dict(self.nav_modes),
            "plans": self.plans,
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


@dataclass
class _Flight:
    """One vehicle in flight: its record, true state, navigator, model and score."""

    spec: VehicleSpec
    run: VehicleRun
    state: VehicleState
    nav: Navigator
    dyn: VehicleDynamics
    score: EngagementScore
    replanner: Replanner | None = None

    @property
    def active(self) -> bool:
        return not self.score.intercepted and self.run.ended is None


def simulate(mission: Mission, law: str | None = None, record: bool = True,
             estimator: str = "auto", occupancy=None,
             free_spaces: FreeSpaceCache | None = None,
             oracle_obstacles: bool = False) -> SimulationResult:
    """Run the whole engagement; ``law`` overrides every vehicle's guidance law;
    ``estimator`` chooses what guidance is fed
    (:func:`companion.navigation.navigator.make_estimator`);
    ``occupancy``: a prebuilt map of the mission's obstacles (default: built here);
    ``free_spaces``: the planner's free spaces, shared across runs of one map (default:
    built here, once per vehicle radius); ``oracle_obstacles``: also compute each
    vehicle's ``oracle_obstacles_time_s`` (:func:`obstacle_oracle_time`; off by default:
    fast marching over the map's lattice costs seconds to a minute per vehicle, more
    than most flights)."""
    check_supported(mission)
    Ts = mission.sample_time_s
    K, traj, p_G = target_path(mission)
    occ = occupancy_for(mission) if occupancy is None else occupancy
    cache = FreeSpaceCache() if free_spaces is None else free_spaces
    flights = [_start(mission, v, p_G, law, occ, record, estimator, cache, oracle_obstacles)
               for v in mission.vehicles]

    # the same measurement model as the SITL target publisher: rate, noise, dropouts
    sensor = MeasurementModel(mission.target.measurement, traj)
    planner = SynchronousPlanner() if mission.arrival == "synchronous" else None
    last_sample = -1
    n_flown = 0
    for k in range(K):
        active = [i for i, f in enumerate(flights) if f.active]
        if not active:
            break
        t = k * Ts
        n_flown = k + 1
        # every sample taken since the last step, in order (None inside a dropout)
        n_now = sensor.index_at(t)
        samples = [m for n in range(last_sample + 1, n_now + 1)
                   if (m := sensor.measure(n)) is not None]
        last_sample = max(last_sample, n_now)
        estimates = {i: _measured(flights[i].nav, samples, t) for i in active}
        speeds = ({} if planner is None else synchronous_speeds(
            planner, k, t, [f.state for f in flights], [f.nav for f in flights], estimates))
        for i in active:
            _fly_step(mission, flights[i], k, p_G, estimates[i], speeds.get(i), record)
    runs = [_finished(f) for f in flights]
    return SimulationResult(mission, law or _common_law(runs), runs, traj, n_flown)


def _start(mission: Mission, v: VehicleSpec, p_G: np.ndarray, law: str | None,
           occ: OccupancyMap | None, record: bool, estimator: str,
           cache: FreeSpaceCache, oracle_obstacles: bool = False) -> _Flight:
    """A vehicle at its start: navigator, re-planner (a map and ``map.planner.enabled``),
    vehicle model, oracle times and first score."""
    Ts, R = mission.sample_time_s, mission.capture_radius_m
    assert v.limits is not None  # the loader fills every vehicle's limits
    fence = None if mission.geofence is None else mission.geofence.bounds_m
    replanner = None if occ is None else replanner_for(mission, v, occ, cache)
    p = nav_params(v, Ts, law, guard=guard_for(mission, v, occ), fence_m=fence,
                   los_covariance=record,
                   planning=None if replanner is None else planning_rule(mission))
    nav = Navigator(p, make_estimator(mission.target.measurement, exact=True, kind=estimator))
    dyn = VehicleDynamics(v.limits, v.dynamics.time_constant_s, v.dynamics.max_accel_m_s2)
    run = VehicleRun(name=v.name, law=p.law.name)
    run.oracle_time_s = oracle_time_piecewise(
        p_G, Ts, v.position_m, v.limits.v_max_m_s, R, mission.max_time_s)
    if occ is not None and oracle_obstacles:
        run.oracle_obstacles_time_s = obstacle_oracle_time(mission, v, occ, p_G)
    run.positions_m.append(v.position_m.copy())
    score = EngagementScore(R, occ, v.radius_m)
    score.begin(v.position_m, p_G[0] - v.position_m, capture_time_s=0.0)
    return _Flight(v, run, initial_state(v, p_G[0]), nav, dyn, score, replanner)


def obstacle_oracle_time(mission: Mission, v: VehicleSpec, occ: OccupancyMap,
                         p_G: np.ndarray) -> float | None:
    """``t*_obs`` (:func:`obstacles.geodesic.oracle_obstacles_time`): the geodesic field
    over the free space of the vehicle's centre (``R`` = body radius + safety margin)
    from its start, the mission's true target path (linear between steps), ``v_max``
    (the mission speed where the bound is open) and the capture radius, on the grid of
    the sample time up to ``max_time``; None without the map's decomposition."""
    decomp = getattr(occ, "decomposition", None)
    if decomp is None:
        return None
    assert v.limits is not None  # the loader fills every vehicle's limits
    Ts = mission.sample_time_s
    radius = v.radius_m + map_spec(mission).safety_margin_m
    field_ = geodesic_field(decomp, radius, v.position_m)
    v_max = v.limits.v_max_m_s if math.isfinite(v.limits.v_max_m_s) else v.physical_speed_m_s
    last = len(p_G) - 1

    def target_at(t: float) -> np.ndarray:
        x = min(max(t / Ts, 0.0), float(last))
        k = min(int(x), last - 1) if last > 0 else 0
        w = x - k
        return p_G[k] if last == 0 else (1.0 - w) * p_G[k] + w * p_G[k + 1]

    return oracle_obstacles_time(field_, target_at, v_max, mission.max_time_s, Ts,
                                 mission.capture_radius_m)


def _measured(nav: Navigator, samples: list, t_s: float) -> TargetEstimate | None:
    """Feed the step's new target samples to the navigator; its estimate at ``t_s``."""
    for sample in samples:
        nav.measure(sample.t_s, sample.p_enu_m, sample.v_enu_m_s, sample.position_cov_diag_m2)
    return nav.estimate_at(t_s)


def _fly_step(mission: Mission, f: _Flight, k: int, p_G: np.ndarray,
              estimate: TargetEstimate | None, speed: float | None, record: bool) -> None:
    """One step of one vehicle: navigation, the vehicle model, then the score."""
    Ts = mission.sample_time_s
    t = k * Ts
    dt = min(Ts, mission.max_time_s - t)
    state, run = f.state, f.run
    if estimate is None:  # nothing seen yet: fly on as before
        new_state = advance(state, state.flight.velocity, dt, f.dyn)
    else:
        plan = _replanned(f, t, estimate, record)
        step = f.nav.step(k, t, state.p_m, state.flight, estimate, state.v_m_s, speed,
                          plan=plan)
        new_state = advance(state, step.v_setpoint, dt, f.dyn)
        run.infeasible_steps += not step.feasible
        run.nav_modes[str(step.nav_mode)] = run.nav_modes.get(str(step.nav_mode), 0) + 1
        if step.geofence:  # the fence action ends this vehicle's engagement
            assert mission.geofence is not None
            run.ended = geofence_failsafe(mission.geofence.action)
        if step.guard_action != GuardAction.NONE:
            run.guard_actions[step.guard_action] = (
                run.guard_actions.get(step.guard_action, 0) + 1)
        if record:
            run.steps.append(step)
    v_G = (p_G[k + 1] - p_G[k]) / Ts
    p_G_end = p_G[k] + dt * v_G
    scored = f.score.advance(t, dt, state.p_m, new_state.p_m, p_G[k] - state.p_m,
                             p_G_end - new_state.p_m)
    run.positions_m.append(scored.end_m if scored.capture_s is not None
                           else new_state.p_m.copy())
    f.state = new_state


def _replanned(f: _Flight, t_s: float, estimate: TargetEstimate, record: bool) -> Plan | None:
    """The latest plan for this step: re-planned first when due (the period of
    ``map.planner.replan_hz`` has passed, or the vehicle strayed from the path) and
    wanted (:meth:`~companion.navigation.planning.Replanner.wanted`: not while parallel
    navigation goes on with the segment to the target clear, where no plan is read)."""
    rp = f.replanner
    if rp is None:
        return None
    last = f.nav.last_step
    prev = NavMode.PARALLEL if last is None else last.nav_mode
    if rp.due(t_s, f.state.p_m) and rp.wanted(t_s, f.state.p_m, estimate.p_m, prev):
        plan = rp.replan(t_s, f.state.p_m, estimate)
        f.run.plans = rp.plans
        if record:
            f.run.plan_history.append(plan)
    return rp.plan


def _finished(f: _Flight) -> VehicleRun:
    """The vehicle's record with its score."""
    run, score = f.run, f.score
    run.intercepted, run.time_s = score.intercepted, score.time_s
    run.miss_distance_m, run.path_length_m = score.miss_distance_m, score.path_length_m
    run.collisions, run.min_clearance_m = score.collisions, score.min_clearance_m
    run.intercept_point_m = score.intercept_point_m
    return run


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


def _common_law(runs: list[VehicleRun]) -> str:
    laws = {r.law for r in runs}
    return laws.pop() if len(laws) == 1 else "mixed"
