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
* capture within the step: :func:`guidance.intercept.step_approach_batch`.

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

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from companion.campaign.outcome import RunOutcomes, VehicleOutcome
from companion.mission.model import Mission, TargetSpec
from companion.navigation.scenario import initial_state, target_path
from companion.navigation.step import leaves_fence, nav_params
from estimation.batch_tracker import BatchIMMTracker
from estimation.target_estimate import PerfectMeasurementBatch
from guidance.intercept import step_approach_batch
from guidance.law import Engagement
from guidance.limits import FlightBatch, apply_limits_batch
from guidance.oracle import oracle_time_piecewise
from sitl_harness.models.measurement import BLOCK, MeasurementModel, noise_block
from sitl_harness.models.vehicle import VehicleDynamics, advance_batch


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


def fly_batch(mission: Mission, seeds: Sequence[int],
              targets: Sequence[TargetSpec] | None = None) -> list[RunOutcomes | None]:
    """Fly ``mission`` once per measurement seed, in lockstep; per seed the vehicles'
    outcomes (as :func:`companion.campaign.plan.fly`), None for a diverted run.

    ``targets`` (one per seed) replaces the mission's target motion run by run: grid
    points that differ only in the target's ``position``, ``speed``, angles or
    ``waypoints`` fly in one batch (the target's ``measurement`` is the mission's).
    ``ValueError`` if :func:`batch_reason` names a reason."""
    why = batch_reason(mission)
    if why is not None:
        raise ValueError(f"the lockstep engine cannot fly this mission: {why}")
    S = len(seeds)
    Ts = mission.sample_time_s
    R = mission.capture_radius_m
    meas = mission.target.measurement
    if targets is not None and len(targets) != S:
        raise ValueError(f"{len(targets)} targets for {S} seeds")
    # each distinct target motion: its path, sensor and the rows that fly against it
    motions: dict[int, tuple[np.ndarray, MeasurementModel, list[int]]] = {}
    row_motion = []
    for s in range(S):
        tg = mission.target if targets is None else targets[s]
        if id(tg) not in motions:
            row_mission = replace(mission, target=replace(tg, measurement=meas))
            K, traj, path = target_path(row_mission)
            motions[id(tg)] = (path, MeasurementModel(meas, traj), [])
        motions[id(tg)][2].append(s)
        row_motion.append(id(tg))
    groups = [(sensor, np.array(rows)) for _, sensor, rows in motions.values()]
    p_G = np.stack([motions[m][0] for m in row_motion], axis=1)  # (K + 1, S, 3)
    sensor = groups[0][0]  # the sample times and dropouts are every row's
    noise = _Noise(seeds)
    sp, sv = sensor.position_sigma_m, sensor.velocity_sigma_m_s
    # as Navigator.measure: a zero variance (an exact sensor) takes the tracker's floor
    R_p = np.full(3, sp * sp) if sp * sp > 0.0 else None
    # as make_estimator(exact=True): the pass-through for the default perfect measurement
    perfect = meas.is_perfect
    tracker = (PerfectMeasurementBatch(S) if perfect
               else BatchIMMTracker.from_measurement_spec(meas, S))
    diverted = np.zeros(S, dtype=bool) if perfect else tracker.diverted
    fence = None if mission.geofence is None else mission.geofence.bounds_m

    V = len(mission.vehicles)
    params, dyns = [], []
    oracles = np.zeros((V, S))
    p = np.zeros((V, S, 3))
    v = np.zeros((V, S, 3))
    flights: list[FlightBatch] = []
    intercepted = np.zeros((V, S), dtype=bool)
    ended = np.zeros((V, S), dtype=bool)
    time_s = np.full((V, S), np.nan)
    miss = np.zeros((V, S))
    for j, spec in enumerate(mission.vehicles):
        params.append(nav_params(spec, Ts, fence_m=fence, los_covariance=False))
        dyns.append(VehicleDynamics(spec.limits, spec.dynamics.time_constant_s,
                                    spec.dynamics.max_accel_m_s2))
        starts = []
        for path, _, rows in motions.values():
            state = initial_state(spec, path[0])  # heading toward this target's start
            starts += [(r, state) for r in rows]
            t_star = oracle_time_piecewise(path, Ts, spec.position_m, spec.limits.v_max_m_s,
                                           R, mission.max_time_s)
            oracles[j, rows] = np.nan if t_star is None else t_star
        by_row = dict(starts)
        states = [by_row[r] for r in range(S)]
        p[j] = spec.position_m
        v[j] = np.stack([st.v_m_s for st in states])
        flights.append(FlightBatch.stack([st.flight for st in states]))
        d0 = np.linalg.norm(p_G[0] - spec.position_m, axis=-1)
        miss[j] = d0
        intercepted[j] = d0 <= R
        time_s[j, d0 <= R] = 0.0

    last_sample = -1
    for k in range(K):
        active = ~intercepted & ~ended & ~diverted[None, :]
        run_active = active.any(axis=0)
        if not run_active.any():
            break
        t = k * Ts
        dt = min(Ts, mission.max_time_s - t)
        n_now = sensor.index_at(t)
        for n in range(last_sample + 1, n_now + 1):
            if sensor.truth(n) is None:  # a dropout (every row's)
                continue
            t_n, p_true, v_true = _truths(groups, n, p_G)
            if perfect:  # sigma 0: the observation is the truth
                tracker.update(t_n, p_true, v_true, run_active)
                continue
            w = noise(n)  # as MeasurementModel.observe, every seed's draws
            tracker.update(t_n, p_true + sp * w[:, :3], v_true + sv * w[:, 3:], R_p,
                           run_active)
        last_sample = max(last_sample, n_now)
        initialised = tracker.seen if perfect else tracker.initialised
        seen_rows = np.flatnonzero(run_active & initialised & ~diverted)
        est = tracker.estimate(t, seen_rows) if seen_rows.size else None
        where_est = np.full(S, -1)
        where_est[seen_rows] = np.arange(seen_rows.size)
        p_G_end = p_G[k] + dt * ((p_G[k + 1] - p_G[k]) / Ts)
        for j in range(V):
            rows = np.flatnonzero(active[j] & ~diverted)
            if rows.size == 0:
                continue
            prm = params[j]
            fl = flights[j].take(rows)
            v_sp = fl.velocity  # nothing seen yet: fly on as before
            e_idx = where_est[rows]
            has = e_idx >= 0
            fenced = np.zeros(rows.size, dtype=bool)
            if est is not None and has.any():
                sel = e_idx[has]
                fl_e = fl.take(np.flatnonzero(has))
                eng = Engagement(p_V=p[j, rows[has]], v_V=fl_e.velocity, p_G=est[0][sel],
                                 v_G=est[1][sel], a_G=est[2][sel], speed_m_s=prm.speed_m_s,
                                 Ts=Ts, k=k, t_s=t)
                v_cmd, _ = prm.law.command_batch(eng)
                new_fl, _ = apply_limits_batch(fl_e, v_cmd, prm.limits, Ts)
                v_new = new_fl.velocity
                if prm.fence_m is not None:  # would leave the geofence: brake, then end
                    leave = leaves_fence(p[j, rows[has]], v_new, Ts, prm.fence_m)
                    if leave.any():
                        braked, _ = apply_limits_batch(fl_e, np.zeros_like(v_cmd),
                                                       prm.limits, Ts)
                        v_new = np.where(leave[:, None], braked.velocity, v_new)
                        fenced[has] = leave
                v_sp = v_sp.copy()
                v_sp[has] = v_new
            p0 = p[j, rows]
            p1, v1, fl1 = advance_batch(p0, v[j, rows], fl, v_sp, dt, dyns[j])
            closest, capture = step_approach_batch(p_G[k, rows] - p0, p_G_end[rows] - p1,
                                                   dt, R)
            miss[j, rows] = np.fmin(miss[j, rows], closest)  # as min(): a NaN never wins
            hit = ~np.isnan(capture)
            intercepted[j, rows[hit]] = True
            time_s[j, rows[hit]] = t + capture[hit]
            ended[j, rows[fenced]] = True
            p[j, rows], v[j, rows] = p1, v1
            flights[j] = flights[j].put(rows, fl1)

    out: list[RunOutcomes | None] = []
    for s in range(S):
        if diverted[s]:
            out.append(None)
            continue
        out.append(tuple(
            VehicleOutcome(spec.name, bool(intercepted[j, s]),
                           None if np.isnan(time_s[j, s]) else float(time_s[j, s]),
                           float(miss[j, s]),
                           None if np.isnan(oracles[j, s]) else float(oracles[j, s]), 0)
            for j, spec in enumerate(mission.vehicles)))
    return out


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
        t_n, p_true, v_true = sensor.truth(n)
        return t_n, np.broadcast_to(p_true, (S, 3)), np.broadcast_to(v_true, (S, 3))
    t_n = sensor.time_of(n)
    Ts = sensor.trajectory.Ts
    k = max(int(np.floor(t_n / Ts)), 0)  # TargetTrajectory.position's step
    p_true = p_G[k] + (t_n - k * Ts) * ((p_G[k + 1] - p_G[k]) / Ts)
    kv = sensor.held_step(t_n)
    return t_n, p_true, (p_G[kv + 1] - p_G[kv]) / Ts
