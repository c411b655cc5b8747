"""The lockstep engine of campaigns: many seeds of one obstacle-free mission at once.

A campaign flies one mission again and again with the measurement noise re-drawn
(:mod:`companion.campaign.plan`). Every run of a grid point shares the target's path, the
measurement times, the vehicles' laws, limits and dynamics; only the noise differs.
This engine flies a chunk of seeds together: each quantity of the offline simulator's
loop (:func:`companion.sim.offline.simulate`) carries a leading seed axis and one numpy
call advances every run. It calls the batch forms of the same stages:

* the target measurement: :func:`sitl_harness.models.measurement.noise_block`, the
  draws :class:`~sitl_harness.models.measurement.MeasurementModel` makes per seed;
* the tracker: :class:`estimation.batch_tracker.BatchIMMTracker`, the twin of
  :class:`~estimation.tracker.TargetTracker`'s IMM, tested against it run by run;
* guidance: each law's ``command_batch`` (the same functions as ``command``; the
  literal Table 1 branches through their twin ``table1_velocity_batch``);
* eq (3): :func:`guidance.limits.apply_limits_batch`;
* the vehicle model: :func:`sitl_harness.models.vehicle.advance_batch`;
* the score (capture within the step, miss distance):
  :class:`companion.navigation.scoring.EngagementScoreBatch`, the twin of the
  simulator's :class:`~companion.navigation.scoring.EngagementScore`.

The result of a run is the one-engagement simulator's to round-off (tested seed by
seed) and does not depend on which other seeds share its chunk.

What it does not fly (:func:`batch_reason` says why, and the campaign uses the
one-engagement simulator instead): obstacles or a map (the collision guard searches
per engagement), synchronous arrival (the plan couples the vehicles) and the perfect
measurement (every seed is the same engagement; a campaign flies it once). A run
whose tracker leaves the common path (a manoeuvre fused with a fading factor, a
re-initialisation) is *diverted*: :func:`fly_batch` returns None for it and the
caller re-flies it with :func:`companion.campaign.plan.fly`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from companion.campaign.outcome import RunOutcomes, VehicleOutcome
from companion.campaign.stop import CampaignStopped
from companion.mission.model import Mission, TargetSpec, VehicleSpec
from companion.navigation.scenario import initial_state, target_path
from companion.navigation.scoring import EngagementScoreBatch
from companion.navigation.step import NavParams, leaves_fence, nav_params
from estimation.batch_tracker import BatchIMMTracker
from estimation.target_estimate import PerfectMeasurementBatch
from guidance.law import Engagement
from guidance.limits import FlightBatch, apply_limits_batch
from guidance.oracle import oracle_time_piecewise
from sitl_harness.models.measurement import BLOCK, MeasurementModel, noise_block
from sitl_harness.models.vehicle import VehicleDynamics, VehicleState, advance_batch

__all__ = ["batch_reason", "fly_batch"]


def batch_reason(mission: Mission) -> str | None:
    """None when :func:`fly_batch` flies ``mission``, else why not (one phrase)."""
    if mission.obstacles or mission.map is not None:
        return "obstacles: the collision guard searches per engagement"
    if mission.arrival != "independent":
        return f"arrival: {mission.arrival} couples the vehicles"
    return None


class _Noise:
    """Standard-normal draws per seed, (S, 6) for sample ``n``, a block at a time."""

    def __init__(self, seeds: Sequence[int]) -> None:
        self.seeds = [int(s) for s in seeds]
        self._block = -1
        self._draws = np.zeros((len(self.seeds), BLOCK, 6))

    def __call__(self, n: int) -> np.ndarray:
        block, i = divmod(n, BLOCK)
        if block != self._block:
            self._draws = np.stack([noise_block(s, 0, block) for s in self.seeds])
            self._block = block
        return self._draws[:, i, :]


Motion = tuple[np.ndarray, MeasurementModel, list[int]]  # a target path, its sensor, its rows


def fly_batch(mission: Mission, seeds: Sequence[int],
              targets: Sequence[TargetSpec] | None = None,
              stop: Callable[[], bool] | None = None) -> list[RunOutcomes | None]:
    """Fly ``mission`` once per measurement seed, in lockstep; per seed the vehicles'
    outcomes (as :func:`companion.campaign.plan.fly`), None for a diverted run.

    ``targets`` (one per seed) replaces the mission's target motion run by run: grid
    points that differ only in the target's ``position``, ``speed``, angles or
    ``waypoints`` fly in one batch (the target's ``measurement`` is the mission's).
    ``ValueError`` if :func:`batch_reason` names a reason. ``stop`` is called between
    steps (a step of a 256-run batch takes milliseconds): once it returns True the
    batch is abandoned with :class:`~companion.campaign.stop.CampaignStopped`."""
    why = batch_reason(mission)
    if why is not None:
        raise ValueError(f"the lockstep engine cannot fly this mission: {why}")
    S = len(seeds)
    if targets is not None and len(targets) != S:
        raise ValueError(f"{len(targets)} targets for {S} seeds")
    K, motions, p_G = _target_motions(mission, S, targets)
    feed = _TargetFeed(mission, seeds, [(sensor, np.array(rows)) for _, sensor, rows in motions],
                       p_G)
    fleet = [_VehicleBatch.start(mission, spec, motions, p_G) for spec in mission.vehicles]
    Ts = mission.sample_time_s
    for k in range(K):
        if stop is not None and stop():
            raise CampaignStopped(getattr(stop, "signum", None))
        active = [f.active(feed.diverted) for f in fleet]
        run_active = np.any(active, axis=0)
        if not run_active.any():
            break
        t = k * Ts
        dt = min(Ts, mission.max_time_s - t)
        est, where_est = feed.estimates(t, run_active)
        p_G_end = p_G[k] + dt * ((p_G[k + 1] - p_G[k]) / Ts)
        for f, act in zip(fleet, active, strict=True):
            rows = np.flatnonzero(act & ~feed.diverted)
            if rows.size:
                f.step(k, t, dt, rows, est, where_est[rows], p_G[k, rows], p_G_end[rows])
    return [None if feed.diverted[s] else tuple(f.outcome(s) for f in fleet)
            for s in range(S)]


def _target_motions(mission: Mission, S: int, targets: Sequence[TargetSpec] | None,
                    ) -> tuple[int, list[Motion], np.ndarray]:
    """The step count, each distinct target motion (its path, sensor and the rows that
    fly against it) and every row's target path stacked, (K + 1, S, 3)."""
    meas = mission.target.measurement
    motions: dict[int, Motion] = {}
    row_motion = []
    K = 0
    for s in range(S):
        tg = mission.target if targets is None else targets[s]
        if id(tg) not in motions:
            row_mission = replace(mission, target=replace(tg, measurement=meas))
            K, traj, path = target_path(row_mission)
            motions[id(tg)] = (path, MeasurementModel(meas, traj), [])
        motions[id(tg)][2].append(s)
        row_motion.append(id(tg))
    p_G = np.stack([motions[m][0] for m in row_motion], axis=1)
    return K, list(motions.values()), p_G


class _TargetFeed:
    """The target measurements of every row and their tracker: the batch form of the
    simulator's sensor and :class:`~companion.navigation.navigator.Navigator`."""

    def __init__(self, mission: Mission, seeds: Sequence[int],
                 groups: list[tuple[MeasurementModel, np.ndarray]], p_G: np.ndarray) -> None:
        meas = mission.target.measurement
        S = len(seeds)
        self.groups, self.p_G = groups, p_G
        self.sensor = groups[0][0]  # the sample times and dropouts are every row's
        self.noise = _Noise(seeds)
        sp = self.sensor.position_sigma_m
        # as Navigator.measure: a zero variance (an exact sensor) takes the tracker's floor
        self.R_p = np.full(3, sp * sp) if sp * sp > 0.0 else None
        # as make_estimator(exact=True): the pass-through for the default perfect measurement
        self.perfect: PerfectMeasurementBatch | None = None
        self.imm: BatchIMMTracker | None = None
        if meas.is_perfect:
            self.perfect = PerfectMeasurementBatch(S)
            self.diverted = np.zeros(S, dtype=bool)
        else:
            self.imm = BatchIMMTracker.from_measurement_spec(meas, S)
            self.diverted = self.imm.diverted
        self.last_sample = -1

    def estimates(self, t_s: float, run_active: np.ndarray,
                  ) -> tuple[tuple[np.ndarray, ...] | None, np.ndarray]:
        """Fuse the samples taken up to ``t_s`` into the active rows; the estimates at
        ``t_s`` of the rows seen so far and, per row, its index in them (-1: none)."""
        n_now = self.sensor.index_at(t_s)
        for n in range(self.last_sample + 1, n_now + 1):
            if self.sensor.truth(n) is None:  # a dropout (every row's)
                continue
            t_n, p_true, v_true = _truths(self.groups, n, self.p_G)
            if self.perfect is not None:  # sigma 0: the observation is the truth
                self.perfect.update(t_n, p_true, v_true, run_active)
                continue
            assert self.imm is not None
            w = self.noise(n)  # as MeasurementModel.observe, every seed's draws
            sp, sv = self.sensor.position_sigma_m, self.sensor.velocity_sigma_m_s
            self.imm.update(t_n, p_true + sp * w[:, :3], v_true + sv * w[:, 3:], self.R_p,
                            run_active)
        self.last_sample = max(self.last_sample, n_now)
        initialised = (self.perfect.seen if self.perfect is not None
                       else self.imm.initialised if self.imm is not None else None)
        assert initialised is not None
        seen_rows = np.flatnonzero(run_active & initialised & ~self.diverted)
        where_est = np.full(run_active.shape[0], -1)
        where_est[seen_rows] = np.arange(seen_rows.size)
        if not seen_rows.size:
            return None, where_est
        tracker = self.perfect if self.perfect is not None else self.imm
        assert tracker is not None
        return tuple(tracker.estimate(t_s, seen_rows)), where_est


@dataclass
class _VehicleBatch:
    """One mission vehicle over every row: its step parameters and model, the rows'
    states and their score."""

    name: str
    params: NavParams
    dyn: VehicleDynamics
    oracles: np.ndarray  # (S,), NaN: no oracle time
    p: np.ndarray  # (S, 3)
    v: np.ndarray  # (S, 3)
    flights: FlightBatch
    ended: np.ndarray  # (S,) bool: a failsafe (the geofence) ended the run
    score: EngagementScoreBatch

    @classmethod
    def start(cls, mission: Mission, spec: VehicleSpec, motions: list[Motion],
              p_G: np.ndarray) -> _VehicleBatch:
        S = p_G.shape[1]
        Ts, R = mission.sample_time_s, mission.capture_radius_m
        assert spec.limits is not None  # the loader fills every vehicle's limits
        fence = None if mission.geofence is None else mission.geofence.bounds_m
        oracles = np.zeros(S)
        states: dict[int, VehicleState] = {}
        for path, _, rows in motions:
            state = initial_state(spec, path[0])  # heading toward this target's start
            states.update((r, state) for r in rows)
            t_star = oracle_time_piecewise(path, Ts, spec.position_m, spec.limits.v_max_m_s,
                                           R, mission.max_time_s)
            oracles[rows] = np.nan if t_star is None else t_star
        by_row = [states[r] for r in range(S)]
        return cls(spec.name, nav_params(spec, Ts, fence_m=fence, los_covariance=False),
                   VehicleDynamics(spec.limits, spec.dynamics.time_constant_s,
                                   spec.dynamics.max_accel_m_s2),
                   oracles, np.broadcast_to(spec.position_m, (S, 3)).copy(),
                   np.stack([st.v_m_s for st in by_row]),
                   FlightBatch.stack([st.flight for st in by_row]), np.zeros(S, dtype=bool),
                   EngagementScoreBatch.begin(p_G[0] - spec.position_m, R))

    def active(self, diverted: np.ndarray) -> np.ndarray:
        return ~self.score.intercepted & ~self.ended & ~diverted

    def step(self, k: int, t: float, dt: float, rows: np.ndarray,
             est: tuple[np.ndarray, ...] | None, e_idx: np.ndarray, p_G0: np.ndarray,
             p_G1: np.ndarray) -> None:
        """One step of the rows ``rows``: guidance where they have an estimate (row
        ``rows[i]``'s is ``est[.][e_idx[i]]``), eq (3), the fence, the model, the score."""
        prm, Ts = self.params, self.params.Ts
        fl = self.flights.take(rows)
        v_sp = fl.velocity  # nothing seen yet: fly on as before
        has = e_idx >= 0
        fenced = np.zeros(rows.size, dtype=bool)
        if est is not None and has.any():
            sel = e_idx[has]
            fl_e = fl.take(np.flatnonzero(has))
            eng = Engagement(p_V=self.p[rows[has]], v_V=fl_e.velocity, p_G=est[0][sel],
                             v_G=est[1][sel], a_G=est[2][sel], speed_m_s=prm.speed_m_s,
                             Ts=Ts, k=k, t_s=t)
            v_cmd, _ = prm.law.command_batch(eng)
            new_fl, _ = apply_limits_batch(fl_e, v_cmd, prm.limits, Ts)
            v_new = new_fl.velocity
            if prm.fence_m is not None:  # would leave the geofence: brake, then end
                leave = np.asarray(leaves_fence(self.p[rows[has]], v_new, Ts, prm.fence_m))
                if leave.any():
                    braked, _ = apply_limits_batch(fl_e, np.zeros_like(v_cmd), prm.limits, Ts)
                    v_new = np.where(leave[:, None], braked.velocity, v_new)
                    fenced[has] = leave
            v_sp = v_sp.copy()
            v_sp[has] = v_new
        p0 = self.p[rows]
        p1, v1, fl1 = advance_batch(p0, self.v[rows], fl, v_sp, dt, self.dyn)
        self.score.advance(rows, t, dt, p_G0 - p0, p_G1 - p1)
        self.ended[rows[fenced]] = True
        self.p[rows], self.v[rows] = p1, v1
        self.flights = self.flights.put(rows, fl1)

    def outcome(self, s: int) -> VehicleOutcome:
        """Row ``s``'s outcome, as :func:`companion.campaign.outcome.fly` gives it."""
        t_s, oracle = self.score.time_s[s], self.oracles[s]
        return VehicleOutcome(self.name, bool(self.score.intercepted[s]),
                              None if np.isnan(t_s) else float(t_s),
                              float(self.score.miss_distance_m[s]),
                              None if np.isnan(oracle) else float(oracle), 0)


def _truths(groups: list[tuple[MeasurementModel, np.ndarray]], n: int, p_G: np.ndarray,
            ) -> tuple[float, np.ndarray, np.ndarray]:
    """Sample ``n``'s time and every row's true target position and velocity (S, 3):
    :meth:`MeasurementModel.truth` (one target), or the same arithmetic on the rows'
    stacked paths ``p_G`` (K + 1, S, 3) (``TargetTrajectory.position`` and ``v_at``:
    linear within the step, the step's held velocity), checked against one-by-one
    runs in the tests."""
    S = p_G.shape[1]
    sensor = groups[0][0]
    if len(groups) == 1:
        truth = sensor.truth(n)
        assert truth is not None  # the caller skips dropouts
        t_n, p_true, v_true = truth
        return t_n, np.broadcast_to(p_true, (S, 3)), np.broadcast_to(v_true, (S, 3))
    t_n = sensor.time_of(n)
    Ts = sensor.trajectory.Ts
    k = max(int(np.floor(t_n / Ts)), 0)  # TargetTrajectory.position's step
    p_true = p_G[k] + (t_n - k * Ts) * ((p_G[k + 1] - p_G[k]) / Ts)
    kv = sensor.held_step(t_n)
    return t_n, p_true, (p_G[kv + 1] - p_G[kv]) / Ts
