"""The filterpy target tracker (estimation/tracker.py): consistency, gating, dropouts.

Monte Carlo tests are seeded and assert numbers. Truth for the consistency tests is
drawn from the filter's own model (exact discretisation, w ~ N(0, Q(dt))), so the
NEES must be chi-square with 6 dof: the N-run average lies in
``chi2.ppf([0.025, 0.975], 6 N) / N`` (Bar-Shalom, Li, Kirubarajan 2001, §5.4).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.common import Q_continuous_white_noise, van_loan_discretization
from scipy.stats import chi2

from estimation.target_estimate import TargetEstimate
from estimation.tracker import (
    IMM_MODES,
    MU_VAR_CAP,
    VARPI_VAR_CAP,
    F_ca,
    F_cv,
    Q_ca,
    Q_cv,
    TargetTracker,
)

SIGMA_P = 2.0  # [m] position noise of the simulated measurements
I3 = np.eye(3)


def nees_band(n_runs: int, dof: int = 6) -> tuple[float, float]:
    lo, hi = chi2.ppf([0.025, 0.975], dof * n_runs) / n_runs
    return float(lo), float(hi)


def cv_truth(rng, dts, accel_psd, v0_sigma):
    """A nearly-constant-velocity track from the CV model itself: (n+1, 6) [p, v]."""
    x = np.concatenate([rng.normal(0.0, 50.0, 3), rng.normal(0.0, v0_sigma, 3)])
    xs = [x]
    for dt in dts:
        x = F_cv(dt) @ x + np.linalg.cholesky(Q_cv(dt, accel_psd)) @ rng.standard_normal(6)
        xs.append(x)
    return np.array(xs)


def run_nees(model, rng, n_runs, dts, accel_psd=1.0, v0_sigma=10.0):
    """NEES[run, step] of ``model`` on CV truth with measurement times ``cumsum(dts)``."""
    t = np.concatenate([[0.0], np.cumsum(dts)])
    out = np.empty((n_runs, len(t)))
    for r in range(n_runs):
        X = cv_truth(rng, dts, accel_psd, v0_sigma)
        Z = X[:, 0:3] + rng.normal(0.0, SIGMA_P, (len(t), 3))
        tr = TargetTracker(model, accel_psd=accel_psd, position_sigma_m=SIGMA_P,
                           init_velocity_sigma_m_s=v0_sigma)
        for k in range(len(t)):
            tr.update(t[k], Z[k])
            out[r, k] = tr.nees(X[k])
        # the 0.9997 gate rejects ~0.03 % of good data, no more
        assert tr.counters["gated"] <= max(2, 0.003 * len(t)), tr.counters
    return out


def turning_track(rng, duration_s=40.0, dt=0.1, speed=10.0, omega=0.3):
    """10 s straight, 10 s turning at ``omega`` (3 m/s^2 at 10 m/s), alternately
    left and right; returns t, p, v and the boolean 'turning' per step."""
    n = round(duration_s / dt)
    t = np.arange(n) * dt
    turning = (t // 10) % 2 == 1
    w = np.where(turning, omega, 0.0) * np.where((t // 20) % 2 == 1, -1.0, 1.0)
    psi = rng.uniform(-np.pi, np.pi) + np.concatenate([[0.0], np.cumsum(w[:-1] * dt)])
    v = np.stack([speed * np.cos(psi), speed * np.sin(psi), np.full(n, 0.5)], axis=1)
    p = np.concatenate([[np.zeros(3)], np.cumsum(v[:-1] * dt, axis=0)])
    return t, p, v, turning


# --------------------------------------------------------------------- the models


def test_F_and_Q_match_the_continuous_models_van_loan():
    """The [p, v, a] order and the spectral densities: F, Q equal filterpy's Van Loan
    discretisation of p' = v (+ a' = j) with white acceleration (jerk) noise."""
    dt, q_a, q_j = 0.37, 0.8, 2.5
    A = np.zeros((6, 6))
    A[0:3, 3:6] = I3
    G = np.zeros((6, 3))
    G[3:6] = math.sqrt(q_a) * I3
    phi, Q = van_loan_discretization(A, G, dt)
    assert F_cv(dt) == pytest.approx(phi, abs=1e-12)
    assert Q_cv(dt, q_a) == pytest.approx(Q, abs=1e-12)
    A = np.zeros((9, 9))
    A[0:3, 3:6] = I3
    A[3:6, 6:9] = I3
    G = np.zeros((9, 3))
    G[6:9] = math.sqrt(q_j) * I3
    phi, Q = van_loan_discretization(A, G, dt)
    assert F_ca(dt) == pytest.approx(phi, abs=1e-12)
    assert Q_ca(dt, q_j) == pytest.approx(Q, abs=1e-12)
    # filterpy's own helper, [p, v, a] ordering (order_by_dim=False)
    assert Q_cv(dt, q_a) == pytest.approx(
        Q_continuous_white_noise(2, dt, q_a, block_size=3, order_by_dim=False), abs=1e-15)
    assert Q_ca(dt, q_j) == pytest.approx(
        Q_continuous_white_noise(3, dt, q_j, block_size=3, order_by_dim=False), abs=1e-15)
    # the IMM's CV mode in 9 states: acceleration reset to zero, tiny noise
    F9, Q9 = F_cv(dt, 9), Q_cv(dt, q_a, 9)
    assert np.all(F9[6:9, :] == 0.0) and np.all(F9[:, 6:9] == 0.0)
    assert Q9[0:6, 0:6] == pytest.approx(Q_cv(dt, q_a))
    assert 0.0 < Q9[6, 6] < 1e-6


def test_constructor_rejects_bad_arguments():
    with pytest.raises(ValueError, match="model must be one of"):
        TargetTracker("kalman")
    with pytest.raises(ValueError, match="accel_psd"):
        TargetTracker("cv", accel_psd=-1.0)
    with pytest.raises(ValueError, match="gate_prob"):
        TargetTracker(gate_prob=1.5)
    with pytest.raises(RuntimeError, match="not initialised"):
        TargetTracker().estimate()


# --------------------------------------------------------------------- consistency


def test_cv_nees_lies_in_the_chi2_band():
    rng = np.random.default_rng(101)
    n_runs = 50
    nees = run_nees("cv", rng, n_runs, np.full(199, 0.1))  # 50 runs x 200 steps, 10 Hz
    lo, hi = nees_band(n_runs)  # (5.08, 7.00) for 50 runs
    anees = nees.mean(axis=0)
    inside = np.mean((anees >= lo) & (anees <= hi))
    assert lo <= anees.mean() <= hi, (anees.mean(), lo, hi)
    assert inside >= 0.85, inside  # ~95 % of the per-step averages inside the band
    assert anees.mean() == pytest.approx(6.0, abs=0.6)


def test_irregular_intervals_stay_consistent():
    rng = np.random.default_rng(202)
    n_runs = 30
    dts = rng.uniform(0.02, 0.3, 149)
    nees = run_nees("cv", rng, n_runs, dts)
    lo, hi = nees_band(n_runs)
    anees = nees.mean(axis=0)
    assert 0.9 * lo <= anees.mean() <= 1.1 * hi, anees.mean()
    assert np.mean((anees >= lo) & (anees <= hi)) >= 0.75
    # the IMM on the same kind of data: consistent within a generous band
    nees_imm = run_nees("imm", rng, 10, dts[:80])
    assert 3.0 <= nees_imm.mean() <= 9.0, nees_imm.mean()


# ----------------------------------------------------------------- manoeuvres, IMM


@pytest.fixture(scope="module")
def turning_runs():
    """Position / velocity errors of CV, IMM and finite differences on turning tracks,
    and the IMM mode probabilities over time."""
    rng = np.random.default_rng(303)
    res = {"cv": ([], []), "imm": ([], []), "fd": ([], [])}
    modes, turning_flags = [], []
    for _ in range(4):
        t, p, v, turning = turning_track(rng)
        Z = p + rng.normal(0.0, SIGMA_P, p.shape)
        for model in ("cv", "imm"):
            tr = TargetTracker(model, position_sigma_m=SIGMA_P)
            for k in range(len(t)):
                tr.update(t[k], Z[k])
                if k >= 50:  # after 5 s of convergence
                    e = tr.estimate()
                    res[model][0].append(np.sum((e.p_m - p[k]) ** 2))
                    res[model][1].append(np.sum((e.v_m_s - v[k]) ** 2))
                if model == "imm":
                    modes.append(tr.mode_prob)
                    turning_flags.append(turning[k])
            assert tr.counters["gated"] <= 2, (model, tr.counters)
        fd = np.diff(Z, axis=0) / np.diff(t)[:, None]
        res["fd"][1].extend(np.sum((fd[49:] - v[50:]) ** 2, axis=1))
    rmse = {m: tuple(math.sqrt(np.mean(e)) if e else math.nan for e in res[m]) for m in res}
    return rmse, np.array(modes), np.array(turning_flags), t


def test_imm_beats_cv_on_a_turning_target(turning_runs):
    rmse, *_ = turning_runs
    p_cv, v_cv = rmse["cv"]
    p_imm, v_imm = rmse["imm"]
    v_fd = rmse["fd"][1]
    assert p_imm < 0.9 * p_cv, (p_imm, p_cv)
    assert v_imm < v_cv, (v_imm, v_cv)
    assert v_imm * 10.0 < v_fd, (v_imm, v_fd)  # ~2 m/s against ~40 m/s


def test_mode_prob_follows_the_manoeuvre(turning_runs):
    """CA gains probability while the target turns, CV while it flies straight."""
    _, modes, turning, t = turning_runs
    ca = IMM_MODES.index("ca")
    assert np.allclose(modes.sum(axis=1), 1.0)
    # second half of each 10 s segment (after the switch has had time to show)
    late = np.tile((t % 10.0) >= 5.0, len(modes) // len(t))
    late &= np.tile(t >= 10.0, len(modes) // len(t))
    p_ca_turn = modes[late & turning, ca].mean()
    p_ca_straight = modes[late & ~turning, ca].mean()
    assert p_ca_turn > 0.6, p_ca_turn
    assert p_ca_straight < 0.4, p_ca_straight


# ------------------------------------------------------------ Markov index convention


def test_mode_transition_rows_are_from_columns_are_to():
    """mode_transition[i, j] = P(mode j after T | mode i): rows sum to 1 and the mode
    probabilities propagate as the row vector mode_prob @ M (filterpy's code; its
    docstring says the opposite)."""
    M = np.array([[1.0, 0.0], [0.5, 0.5]])  # CV absorbing; CA -> CV with 0.5 per second
    tr = TargetTracker(mode_prob=(0.0, 1.0), mode_transition=M, mode_transition_dt_s=1.0)
    for dt in (0.0, 0.05, 0.3, 1.0, 7.0):
        Mdt = tr.mode_transition_for(dt)
        assert Mdt.sum(axis=1) == pytest.approx([1.0, 1.0])
        assert np.all(Mdt >= 0.0)
    assert tr.mode_transition_for(1.0) == pytest.approx(M)
    assert tr.mode_transition_for(0.3) @ tr.mode_transition_for(0.7) == pytest.approx(M)

    tr.update(0.0, np.zeros(3))
    assert tr.mode_prob == pytest.approx([0.0, 1.0], abs=1e-9)
    assert tr.predicted_mode_prob(1.0) == pytest.approx([0.5, 0.5])  # row 1 of M
    tr.predict_to(1.0)  # coasting: no update, only the Markov chain acts
    assert tr.mode_prob == pytest.approx([0.5, 0.5])
    tr.predict_to(2.0)
    assert tr.mode_prob == pytest.approx(np.array([0.0, 1.0]) @ M @ M)  # [0.75, 0.25]
    for _ in range(10):  # ten steps of 0.1 s equal one of 1 s
        tr.predict_to(tr.t_s + 0.1)
    assert tr.mode_prob == pytest.approx([0.875, 0.125])


def test_mode_transition_must_be_row_stochastic_with_a_generator():
    with pytest.raises(ValueError, match="row-stochastic"):
        TargetTracker(mode_transition=[[0.9, 0.5], [0.1, 0.5]])  # columns sum to 1
    with pytest.raises(ValueError, match="generator"):
        TargetTracker(mode_transition=[[0.0, 1.0], [1.0, 0.0]])  # swaps every T
    with pytest.raises(ValueError, match="2x2"):
        TargetTracker(mode_transition=np.eye(3))


# ----------------------------------------------------------------------- gating


def _converged(model="imm", n=100, rng=None, v=(6.0, -3.0, 1.0), **kw):
    rng = np.random.default_rng(7) if rng is None else rng
    tr = TargetTracker(model, position_sigma_m=SIGMA_P, **kw)
    v = np.asarray(v)
    for k in range(n):
        tr.update(0.1 * k, v * 0.1 * k + rng.normal(0.0, SIGMA_P, 3))
    return tr, v


def test_outliers_are_gated_and_inliers_kept():
    rng = np.random.default_rng(404)
    n = 600
    t = np.arange(n) * 0.1
    v = np.array([8.0, 4.0, -1.0])
    p = t[:, None] * v
    Z = p + rng.normal(0.0, SIGMA_P, p.shape)
    outlier = rng.random(n) < 0.05
    outlier[:10] = False
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    Z[outlier] += d[outlier] * rng.uniform(50.0, 100.0, (n, 1))[outlier]

    results = {}
    for gate_prob in (0.9997, None):
        tr = TargetTracker(position_sigma_m=SIGMA_P, gate_prob=gate_prob)
        status, err = [], []
        for k in range(n):
            status.append(tr.update(t[k], Z[k]).status)
            e = tr.estimate()
            err.append(e.p_m - p[k])
            if gate_prob is not None and k >= 20:
                # within a few sigma of the truth at every step
                pos_nees = err[-1] @ np.linalg.solve(e.P[0:3, 0:3], err[-1])
                assert pos_nees < chi2.ppf(0.9999, 3), (k, pos_nees)
        results[gate_prob] = (np.array(status), np.array(err), dict(tr.counters))
    status, err, counters = results[0.9997]
    assert np.all(status[outlier] == "gated")
    assert counters["gated"] == np.sum(status == "gated") >= outlier.sum() > 20
    inlier_accepted = np.mean(status[~outlier] != "gated")
    assert inlier_accepted >= 0.99, inlier_accepted
    rmse_gated = math.sqrt(np.mean(np.sum(err[20:] ** 2, axis=1)))
    rmse_open = math.sqrt(np.mean(np.sum(results[None][1][20:] ** 2, axis=1)))
    assert rmse_gated < 1.5 and rmse_open > 4.0 * rmse_gated, (rmse_gated, rmse_open)


def test_a_lost_track_is_reinitialised_after_consecutive_gating():
    tr, v = _converged("cv", max_consecutive_gated=5)
    t0 = tr.t_s
    jump = np.array([300.0, 0.0, 0.0])  # the source switched to another object
    statuses = [tr.update(t0 + 0.1 * (k + 1), jump + v * 0.1 * k).status for k in range(8)]
    assert statuses[:4] == ["gated"] * 4
    assert statuses[4] == "reinitialised"
    assert statuses[5:] == ["accepted"] * 3
    assert tr.counters["reinits"] == 1
    assert np.linalg.norm(tr.estimate().p_m - (jump + v * 0.7)) < 3.0



def _dithering_track(n: int, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's Example 1 target (speed 6.49 m/s, elevation pi/3 - k pi/60 +
    (k pi/120)^2 per 0.1 s step): times, positions, velocities. By 30 s it loops at
    3.6 rad/s, accelerating at ~23 m/s^2: far outside both of the IMM's models."""
    t = np.arange(n) * dt
    k = t / 0.1
    mu = math.pi / 3 - k * math.pi / 60 + (k * math.pi / 120) ** 2
    varpi = -math.pi / 7 + k * (math.pi / 110 - math.pi / 78)
    v = 6.49 * np.stack([np.cos(mu) * np.cos(varpi), np.cos(mu) * np.sin(varpi),
                         np.sin(mu)], axis=1)
    p = np.concatenate([np.zeros((1, 3)), np.cumsum(v[:-1] * dt, axis=0)])
    return t, p, v


@pytest.mark.parametrize("sigma", [0.0, 0.5])
def test_a_hard_manoeuvre_is_faded_in_not_gated(sigma):
    """Measurements of a target manoeuvring beyond the models arrive in a row and along
    a path: after ``manoeuvre_run`` of them the tracker fuses them with an inflated
    prior instead of refusing them and re-initialising over and over."""
    rng = np.random.default_rng(31)
    t, p, v = _dithering_track(600, 0.05)  # 30 s at 20 Hz
    z_p = p + sigma * rng.normal(size=p.shape)
    z_v = v + 0.5 * sigma * rng.normal(size=v.shape)
    results = {}
    for run in (3, None):
        tr = TargetTracker(position_sigma_m=sigma, velocity_sigma_m_s=sigma / 2,
                           manoeuvre_run=run)
        err = []
        for k in range(len(t)):
            tr.update(t[k], z_p[k], z_v[k])
            err.append(np.linalg.norm(tr.estimate().p_m - p[k]))
        results[run] = (dict(tr.counters), np.array(err))
    counters, err = results[3]
    seen = counters["updates"] + counters["gated"]
    assert counters["faded"] > 0.05 * seen, counters  # the manoeuvre was recognised
    assert counters["gated"] < 0.1 * seen, counters
    assert counters["reinits"] == 0, counters
    assert np.max(err[20:]) < max(1.0, 4 * sigma), np.max(err[20:])
    plain = results[None][0]  # plain gating: refused, re-initialised repeatedly
    assert plain["reinits"] >= 3 and plain["gated"] > 2 * counters["gated"], plain


def test_a_burst_of_wild_points_is_not_taken_for_a_manoeuvre():
    """Three or more outliers in a row that jump about (here 40-80 m in random
    directions) stay gated: they do not lie along any path the target could fly."""
    tr, v = _converged("imm", n=100)
    rng = np.random.default_rng(8)
    t0 = tr.t_s
    statuses = []
    for j in range(1, 6):
        d = rng.normal(size=3)
        d *= rng.uniform(40.0, 80.0) / np.linalg.norm(d)
        t = t0 + 0.1 * j
        statuses.append(tr.update(t, v * t + d).status)
    assert statuses == ["gated"] * 5, statuses
    assert tr.counters["faded"] == 0
    # and the track is still good: the next true measurement is accepted
    t = t0 + 0.6
    assert tr.update(t, v * t).status == "accepted"


# ---------------------------------------------------------------------- dropouts


def test_dropout_predicts_then_recovers():
    rng = np.random.default_rng(505)
    dt = 0.1
    tr = TargetTracker(position_sigma_m=SIGMA_P)
    v1, v2 = np.array([10.0, 0.0, 0.0]), np.array([0.0, 10.0, 0.5])
    p = np.zeros(3)
    t = 0.0
    trace = []
    for k in range(350):  # data 0-20 s, dropout 20-25 s (target turns 90 deg), data 25-35 s
        t = k * dt
        v = v1 if t < 22.0 else v2
        if 20.0 <= t < 25.0:
            tr.predict_to(t)
            trace.append(np.trace(tr.estimate().P[0:3, 0:3]))
        else:
            assert tr.update(t, p + rng.normal(0.0, SIGMA_P, 3)).accepted
            if t >= 27.0:  # 2 s after the data returned
                e = tr.estimate()
                assert np.linalg.norm(e.p_m - p) < 4.0 * SIGMA_P, t
                assert np.linalg.norm(e.v_m_s - v) < 3.0, (t, e.v_m_s)
        est = tr.estimate()
        assert np.all(np.isfinite(est.P)) and np.all(np.isfinite(est.p_m))
        p = p + v * dt
    assert np.all(np.diff(trace) > 0.0)  # covariance grows through the dropout
    assert trace[-1] > 10.0 * trace[0]
    assert tr.counters["predictions"] >= 349
    assert tr.counters["reinits"] == 0  # 5 s < reinit_gap_s


def test_a_long_gap_reinitialises_from_the_next_measurement():
    tr, _ = _converged("imm")
    t0 = tr.t_s
    z = np.array([500.0, 20.0, 3.0])
    out = tr.update(t0 + 10.5, z)
    assert out.status == "reinitialised" and out.accepted
    est = tr.estimate()
    assert est.p_m == pytest.approx(z)
    assert est.v_m_s == pytest.approx(np.zeros(3))  # diffuse again: velocity unknown
    assert est.P[3, 3] == pytest.approx(20.0**2)
    assert tr.counters["reinits"] == 1
    tr2, _ = _converged("imm", reinit_gap_s=None)
    assert tr2.update(tr2.t_s + 10.5, tr2.estimate(tr2.t_s + 10.5).p_m).status == "accepted"


def test_nan_and_inf_measurements_never_reach_the_state():
    tr = TargetTracker()
    assert tr.update(0.0, [np.nan, 0.0, 0.0]).status == "invalid"
    assert not tr.is_initialised
    tr, _ = _converged("imm")
    before = tr.estimate()
    t1 = tr.t_s + 0.1
    bad = [
        dict(t_s=t1, p_enu=[np.nan, 1.0, 2.0]),
        dict(t_s=t1, p_enu=[np.inf, 1.0, 2.0]),
        dict(t_s=math.nan, p_enu=[0.0, 1.0, 2.0]),
        dict(t_s=math.inf, p_enu=[0.0, 1.0, 2.0]),
        dict(t_s=t1, p_enu=[0.0, 1.0]),
        dict(t_s=t1, p_enu=before.p_m, v_enu=[1.0, -np.inf, 0.0]),
        dict(t_s=t1, p_enu=before.p_m, R_p=[np.nan, 1.0, 1.0]),
        dict(t_s=t1, p_enu=before.p_m, R_p=[-1.0, 1.0, 1.0]),
        dict(t_s=t1, p_enu=before.p_m, v_enu=before.v_m_s, R_v=np.full((3, 3), np.inf)),
        dict(t_s=t1, p_enu="abc"),
    ]
    for kw in bad:
        out = tr.update(**kw)
        assert (out.accepted, out.status) == (False, "invalid"), kw
    assert tr.counters["invalid"] == len(bad)
    after = tr.estimate()
    assert after.t_s == before.t_s
    assert after.p_m == pytest.approx(before.p_m)
    assert np.allclose(after.P, before.P)
    assert np.all(np.isfinite(tr.kf.x)) and np.all(np.isfinite(tr.mode_prob))
    assert tr.update(t1, before.p_m + before.v_m_s * 0.1).accepted  # still tracking


def test_out_of_order_measurements_are_dropped_and_backward_prediction_raises():
    tr, _ = _converged("ca")
    t = tr.t_s
    out = tr.update(t - 0.5, np.zeros(3))
    assert (out.accepted, out.status) == (False, "out_of_order")
    assert tr.counters["out_of_order"] == 1 and tr.t_s == t
    with pytest.raises(ValueError, match="backwards"):
        tr.predict_to(t - 0.1)
    with pytest.raises(ValueError, match="cannot predict"):
        tr.estimate(t - 0.1)


# -------------------------------------------------------- measurement covariance


def test_declared_position_variance_is_used():
    tr, _ = _converged("cv")
    t1 = tr.t_s + 0.1
    pred = tr.estimate(t1).p_m
    # position_cov: huge on x, tiny on y: x barely moves, y follows the measurement
    tr_a, _ = _converged("cv")
    out = tr_a.update(t1, pred + np.array([30.0, 1.5, 0.0]), R_p=[1e6, 1e-2, 1e6])
    assert out.accepted
    moved = tr_a.estimate().p_m - pred
    assert abs(moved[0]) < 0.05 and abs(moved[2]) < 1e-6
    assert moved[1] == pytest.approx(1.5, abs=0.05)
    # with the default sigma (2 m) a 3 m offset pulls both axes part way (gain ~ 0.2)
    tr_b, _ = _converged("cv")
    assert tr_b.update(t1, pred + np.array([3.0, 3.0, 0.0])).accepted
    moved_b = tr_b.estimate().p_m - pred
    assert 0.3 < moved_b[0] < 1.5 and moved_b[0] == pytest.approx(moved_b[1])
    # a huge declared variance (full 3x3 form) barely moves the estimate at all
    tr_c, _ = _converged("cv")
    assert tr_c.update(t1, pred + np.array([60.0, -40.0, 20.0]), R_p=np.eye(3) * 1e6).accepted
    assert np.linalg.norm(tr_c.estimate().p_m - pred) < 0.05


def test_velocity_measurements_are_fused():
    rng = np.random.default_rng(606)
    v = np.array([3.0, -7.0, 0.5])
    errs = {}
    for with_v in (False, True):
        tr = TargetTracker("imm", position_sigma_m=SIGMA_P, velocity_sigma_m_s=0.3)
        e = []
        for k in range(60):
            t = 0.1 * k
            vm = v + rng.normal(0.0, 0.3, 3) if with_v else None
            assert tr.update(t, v * t + rng.normal(0.0, SIGMA_P, 3), vm).accepted
            e.append(np.linalg.norm(tr.estimate().v_m_s - v))
        errs[with_v] = float(np.mean(e))
    assert errs[True] < 0.3 < 1.0 < errs[False]


# ------------------------------------------------------------------------ outputs


@pytest.mark.parametrize("model", ["cv", "ca", "imm"])
def test_estimate_at_a_time_does_not_move_the_filter(model):
    tr, _ = _converged(model, n=30)
    t = tr.t_s
    ahead = tr.estimate(t + 0.7)
    assert isinstance(ahead, TargetEstimate) and ahead.P.shape == (9, 9)
    assert tr.t_s == t and tr.estimate().t_s == t
    mp = tr.predicted_mode_prob(t + 0.7)
    tr.predict_to(t + 0.7)
    now = tr.estimate()
    assert now.p_m == pytest.approx(ahead.p_m, abs=1e-9)
    assert now.v_m_s == pytest.approx(ahead.v_m_s, abs=1e-9)
    assert np.allclose(now.P, ahead.P, rtol=0.0, atol=1e-9)
    if model == "imm":
        assert tr.mode_prob == pytest.approx(mp)
    else:
        assert tr.mode_prob is None
    if model == "cv":
        assert np.all(now.a_m_s2 == 0.0) and np.all(now.P[6:9, :] == 0.0)


def test_flight_angles_and_their_covariance_match_monte_carlo():
    rng = np.random.default_rng(707)
    A = 0.15 * rng.normal(size=(3, 3))
    R_v = A @ A.T + 0.01 * I3  # correlated velocity covariance, sigma ~ 0.25 m/s
    v = np.array([-6.0, -3.0, 4.0])
    tr = TargetTracker("imm")
    tr.update(0.0, np.zeros(3), v_enu=v, R_v=R_v)  # initialised: P_vv = R_v exactly
    mu, varpi, C = tr.flight_angles()
    assert mu == pytest.approx(math.atan2(4.0, math.hypot(6.0, 3.0)))
    assert varpi == pytest.approx(math.atan2(-3.0, -6.0))
    s = rng.multivariate_normal(v, R_v, 200_000)
    mc = np.cov(np.stack([np.arctan2(s[:, 2], np.hypot(s[:, 0], s[:, 1])),
                          np.arctan2(s[:, 1], s[:, 0])]))
    assert np.diag(C) == pytest.approx(np.diag(mc), rel=0.03)
    rho, rho_mc = (c[0, 1] / math.sqrt(c[0, 0] * c[1, 1]) for c in (C, mc))
    assert rho == pytest.approx(rho_mc, abs=0.02)
    assert abs(rho) > 0.1  # a real correlation, which separate variances would lose


def test_flight_angles_near_zero_speed_are_capped_not_nan():
    tr = TargetTracker("ca")
    tr.update(0.0, np.zeros(3))  # velocity unknown (zero, sigma 20 m/s)
    mu, varpi, C = tr.flight_angles()
    assert np.all(np.isfinite([mu, varpi])) and np.all(np.isfinite(C))
    assert C[0, 0] == pytest.approx(MU_VAR_CAP) and C[1, 1] == pytest.approx(VARPI_VAR_CAP)
    assert np.linalg.eigvalsh(C)[0] >= -1e-12
    tr = TargetTracker("cv", velocity_sigma_m_s=0.1)
    tr.update(0.0, np.zeros(3), v_enu=[0.0, 0.0, 5.0])  # climbing vertically: no heading
    mu, varpi, C = tr.flight_angles()
    assert mu == pytest.approx(math.pi / 2)
    assert np.all(np.isfinite(C)) and C[1, 1] == pytest.approx(VARPI_VAR_CAP)
    assert C[0, 0] < 0.01  # the flight-path angle is still known


def test_counters_and_from_measurement_spec():
    class Spec:  # the fields of companion.mission.model.MeasurementSpec used here
        position_sigma_m = 0.0  # a "perfect" mission: floored, not singular
        velocity_sigma_m_s = 0.25

    tr = TargetTracker.from_measurement_spec(Spec(), model="cv")
    assert tr.velocity_sigma_m_s == 0.25
    for k in range(5):
        assert tr.update(0.1 * k, [k * 1.0, 0.0, 0.0]).accepted
    assert tr.estimate().p_m == pytest.approx([4.0, 0.0, 0.0], abs=1e-4)
    assert set(tr.counters) == {"updates", "gated", "faded", "invalid", "out_of_order", "reinits",
                                "predictions"}
    assert (tr.counters["updates"], tr.counters["predictions"]) == (5, 4)
