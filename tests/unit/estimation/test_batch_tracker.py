"""The batch IMM tracker (estimation/batch_tracker.py) against TargetTracker, run by run.

Every test flies the same measurements through one ``BatchIMMTracker`` and one scalar
``TargetTracker(model="imm")`` per run and asserts, at every measurement, that a run is
diverted exactly when its scalar tracker re-initialises, and that until then
the accept / gate decisions, the counters and the estimates (p, v, a, P; at the
filter time and ahead of it) agree to rounding.

Measurements come from the simulator's own models (``TargetTrajectory``,
``MeasurementModel``) of a weaving target: the same sample times for every run, the
noise seeded per run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from estimation.batch_tracker import BatchIMMTracker
from estimation.tracker import TargetTracker
from sitl_harness.models.measurement import MeasurementModel
from sitl_harness.models.target import TargetTrajectory

RTOL, ATOL = 1e-8, 1e-9
DIVERTING = ("reinitialised", "invalid")  # scalar outcomes the batch hands back


@dataclass(frozen=True)
class Spec:
    """Stand-in for ``companion.mission.model.MeasurementSpec``."""

    rate_hz: float = 10.0
    position_sigma_m: float = 1.0
    velocity_sigma_m_s: float = 0.5
    dropouts_s: tuple[tuple[float, float], ...] = ()
    seed: int = 0


def weaving_target() -> TargetTrajectory:
    """8 m/s, weaving in heading (+-0.9 rad) and climbing and diving a little."""
    return TargetTrajectory(np.array([100.0, 50.0, 30.0]), 8.0, 0.05,
                            mu_fn=lambda k, t: 0.15 * np.sin(0.3 * t),
                            varpi_fn=lambda k, t: 0.9 * np.sin(0.45 * t))


@dataclass
class Sequence:
    """Measurements of ``n`` runs at common times: ``p``, ``v`` (K, n, 3), ``R``
    (K, n, 3) per-axis position variances or None, ``active`` (K, n)."""

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray | None
    R: np.ndarray | None
    active: np.ndarray


def measured(n: int, n_samples: int, *, rate_hz: float = 10.0, velocity: bool = False,
             dropouts: tuple[tuple[float, float], ...] = (), seed0: int = 0,
             per_run_R: bool = False) -> Sequence:
    traj = weaving_target()
    models = [MeasurementModel(Spec(rate_hz=rate_hz, dropouts_s=dropouts, seed=seed0 + b),
                               traj) for b in range(n)]
    t, p, v, R = [], [], [], []
    for k in range(n_samples):
        ms = [mm.measure(k) for mm in models]
        if ms[0] is None:  # a dropout: the same for every run
            continue
        t.append(ms[0].t_s)
        p.append([m.p_enu_m for m in ms])
        v.append([m.v_enu_m_s for m in ms])
        R.append([m.position_cov_diag_m2 * (1.0 + 0.05 * b) for b, m in enumerate(ms)])
    return Sequence(np.array(t), np.array(p), np.array(v) if velocity else None,
                    np.array(R) if per_run_R else None, np.ones((len(t), n), dtype=bool))


def scalar_estimate(tr: TargetTracker, t: float) -> np.ndarray:
    """[p, v, a] (9,) and P (9, 9) of ``tr.estimate(max(t, tr.t_s))``, flattened."""
    e = tr.estimate(max(t, tr.t_s))
    return np.concatenate([e.p_m, e.v_m_s, e.a_m_s2, e.P.ravel()])


def check_estimates(batch: BatchIMMTracker, scalars: list[TargetTracker], t: float,
                    rows: np.ndarray | None = None) -> None:
    p, v, a, P = batch.estimate(t, rows)
    got = np.concatenate([p, v, a, P.reshape(len(p), 81)], axis=1)
    idx = np.arange(batch.n) if rows is None else np.asarray(rows)
    for i, b in enumerate(idx):
        if batch.diverted[b] or not scalars[b].is_initialised:
            assert np.all(np.isnan(got[i])), b
        else:
            np.testing.assert_allclose(got[i], scalar_estimate(scalars[b], t), rtol=RTOL,
                                       atol=ATOL, err_msg=f"run {b} at t={t}")


def fly(seq: Sequence, ahead_s: float | None = None, **kw: object,
        ) -> tuple[BatchIMMTracker, list[TargetTracker], dict[int, tuple[int, str]]]:
    """Both trackers through ``seq``, checked at every measurement (see the module
    notes). Returns the batch, the scalar trackers and {run: (index, status)} of the
    runs diverted."""
    n = seq.active.shape[1]
    batch = BatchIMMTracker(n, **kw)
    scalars = [TargetTracker("imm", **kw) for _ in range(n)]
    diverted: dict[int, tuple[int, str]] = {}
    for k, t in enumerate(seq.t):
        v = None if seq.v is None else seq.v[k]
        R = None if seq.R is None else seq.R[k]
        before = batch.diverted.copy()
        accepted = batch.update(t, seq.p[k], v, R, seq.active[k])
        assert not np.any(before & ~batch.diverted)  # never un-diverted
        for b in range(n):
            if b in diverted or not seq.active[k, b]:
                assert not accepted[b] and batch.diverted[b] == (b in diverted), (k, b)
                continue
            out = scalars[b].update(t, seq.p[k, b], None if v is None else v[b],
                                    None if R is None else R[b])
            if out.status in DIVERTING:
                assert batch.diverted[b], (k, b, out)
                diverted[b] = (k, out.status)
                continue
            assert not batch.diverted[b], (k, b, out)
            assert accepted[b] == out.accepted, (k, b, out)
            for key, count in scalars[b].counters.items():
                assert batch.counters[key][b] == count, (k, b, key)
        check_estimates(batch, scalars, t)
        if ahead_s is not None:
            check_estimates(batch, scalars, t + ahead_s)
    return batch, scalars, diverted


# ------------------------------------------------------------------ the common path


@pytest.mark.parametrize(("velocity", "rate_hz", "per_run_R"),
                         [(False, 10.0, False), (True, 20.0, False), (True, 10.0, True)])
def test_equals_scalar_tracker_run_by_run(velocity, rate_hz, per_run_R):
    """16 seeds, 300 samples, a 2.5 s dropout: every estimate (at the filter time and
    between measurements) and every decision as the scalar tracker's."""
    seq = measured(16, 300, rate_hz=rate_hz, velocity=velocity, per_run_R=per_run_R,
                   dropouts=((8.0, 10.5),) if rate_hz == 10.0 else ((4.0, 6.5),))
    batch, scalars, diverted = fly(seq, ahead_s=0.4 / rate_hz,
                                   position_sigma_m=1.0, velocity_sigma_m_s=0.5)
    assert not diverted and not batch.diverted.any()
    assert len(seq.t) < 300  # the dropout happened
    assert np.all(batch.counters["updates"] + batch.counters["gated"] == len(seq.t))
    assert np.all(batch.t_s == seq.t[-1])
    # the mode probabilities moved off their prior (both modes were exercised)
    assert max(abs(float(tr.mode_prob[1]) - 0.2) for tr in scalars) > 0.05


def test_estimate_between_measurements_and_rows():
    """``estimate`` ahead of the filter time, for a subset of rows (indices, a mask),
    does not move the filter; rows at different filter times in one call."""
    seq = measured(6, 40)
    seq.active[25:, 3] = False  # run 3 stops: its filter time stays behind
    batch, scalars, _ = fly(seq)
    state = batch._x.copy(), batch._P.copy(), batch._mu.copy(), batch.t_s.copy()
    t_last = seq.t[-1]
    for dt in (0.0, 0.03, 0.77, 4.0):
        check_estimates(batch, scalars, t_last + dt)
        check_estimates(batch, scalars, t_last + dt, rows=np.array([4, 3, 1]))
        mask = np.zeros(6, dtype=bool)
        mask[[0, 3]] = True
        p, _, _, P = batch.estimate(t_last + dt, mask)
        assert p.shape == (2, 3) and P.shape == (2, 9, 9)
        np.testing.assert_allclose(P, np.swapaxes(P, 1, 2), rtol=0, atol=0)
    # a time before a run's filter time: its estimate at the filter time
    check_estimates(batch, scalars, seq.t[24] - 1.0)
    for a, b in zip(state, (batch._x, batch._P, batch._mu, batch.t_s), strict=True):
        np.testing.assert_array_equal(a, b)


def test_inactive_runs_are_untouched():
    """Runs left out of an update keep their state bit for bit; runs at different
    filter times are then predicted over their own intervals."""
    rng = np.random.default_rng(7)
    seq = measured(12, 160, velocity=True)
    seq.active = rng.random(seq.active.shape) < 0.7
    seq.active[:, 0] = True
    seq.active[:, 1] = False  # never initialised
    n = seq.active.shape[1]
    batch = BatchIMMTracker(n)
    scalars = [TargetTracker() for _ in range(n)]
    for k, t in enumerate(seq.t):
        act = seq.active[k]
        before = [a.copy() for a in (batch._x, batch._P, batch._mu, batch.t_s,
                                     batch._n_gated_run, batch._last_p)]
        counts = {key: c.copy() for key, c in batch.counters.items()}
        accepted = batch.update(t, seq.p[k], seq.v[k], None, act)
        after = (batch._x, batch._P, batch._mu, batch.t_s, batch._n_gated_run, batch._last_p)
        for a, b in zip(before, after, strict=True):
            np.testing.assert_array_equal(a[..., ~act], b[..., ~act])
        for key, c in batch.counters.items():
            np.testing.assert_array_equal(c[~act], counts[key][~act])
        assert not accepted[~act].any()
        for b in np.flatnonzero(act):
            assert scalars[b].update(t, seq.p[k, b], seq.v[k, b]).accepted == accepted[b]
        check_estimates(batch, scalars, t)
    assert not batch.initialised[1] and np.isnan(batch.t_s[1])
    assert not batch.diverted.any()
    assert len(set(batch.t_s[2:])) > 1  # runs ended at different filter times


# ------------------------------------------------------------------ gating and diverts


def outliers(seq: Sequence, rng: np.random.Generator) -> dict[str, list[int]]:
    """Spoil ``seq`` (10 Hz, 16 runs) in place; returns which runs got what."""
    kinds = {"isolated": [0, 1, 2, 3], "jumps": [4, 5, 6], "manoeuvre": [7, 8, 9],
             "gap": [10, 11], "held": [12, 13], "clean": [14, 15]}
    for b in kinds["isolated"]:  # single wild points, well apart: gated, never lost
        for k in range(40 + 5 * b, len(seq.t), 37):
            seq.p[k, b] += rng.choice([-1.0, 1.0], 3) * 25.0
    for b in kinds["jumps"]:  # wild points jumping about, 4 in a row: re-initialises
        k0 = 60 + 20 * (b - 4)
        for i in range(4):
            seq.p[k0 + i, b, 0] += 60.0 * (-1.0) ** i
    for b in kinds["manoeuvre"]:  # the measurements bend away: fades
        k0 = 100 + 15 * (b - 7)
        seq.p[k0:, b, 1] += 0.5 * 40.0 * (seq.t[k0:] - seq.t[k0]) ** 2
    for b in kinds["gap"]:  # no measurement for longer than reinit_gap_s
        seq.active[70:95, b] = False
    for b in kinds["held"]:  # another object, 3 in a row: a chain that must not start
        k0 = 50 + 10 * (b - 12)
        seq.p[k0:k0 + 3, b, 2] += 40.0
    return kinds


@pytest.mark.parametrize("velocity", [False, True])
def test_gating_and_diverts(velocity):
    """Outliers are refused and manoeuvres faded in as there; a run is diverted exactly
    at the measurement its scalar tracker re-initialises (gated in a row, or after a
    gap), and matched until then."""
    seq = measured(16, 200, velocity=velocity, seed0=100)
    kinds = outliers(seq, np.random.default_rng(3))
    batch, scalars, diverted = fly(seq, ahead_s=0.05, max_consecutive_gated=4,
                                   reinit_gap_s=2.0)
    assert set(np.flatnonzero(batch.diverted)) == set(diverted)
    statuses = {b: s for b, (_, s) in diverted.items()}
    for b in kinds["isolated"] + kinds["held"] + kinds["clean"]:
        assert b not in diverted
    for b in kinds["held"]:
        assert batch.counters["gated"][b] >= 3
    for b in kinds["isolated"]:
        assert batch.counters["gated"][b] == scalars[b].counters["gated"] >= 3
    for b in kinds["jumps"]:
        assert statuses[b] == "reinitialised"
        assert batch.counters["gated"][b] == 3  # three refused, the fourth re-initialises
    for b in kinds["manoeuvre"]:  # followed with fading factors, as the scalar tracker,
        # until the bend outgrows FADE_MAX and both re-initialise
        assert statuses.get(b, "reinitialised") == "reinitialised"
        assert batch.counters["faded"][b] == scalars[b].counters["faded"] >= 1
        assert batch.counters["gated"][b] >= 2  # refused until a chain of 3 starts a fade
    for b in kinds["gap"]:
        assert statuses[b] == "reinitialised" and diverted[b][0] == 95
    # a diverted run is left alone afterwards
    p, _, _, P = batch.estimate(seq.t[-1])
    assert np.all(np.isnan(p[sorted(diverted)])) and np.all(np.isnan(P[sorted(diverted)]))


@pytest.mark.parametrize("kw", [
    {"gate_prob": None},  # no gate: nothing refused, nothing diverted by gating
    {"manoeuvre_run": None, "max_consecutive_gated": 2},  # never fades
    {"manoeuvre_run": 1, "reinit_gap_s": None},
    {"mode_prob": (0.5, 0.5), "mode_transition": [[0.95, 0.05], [0.3, 0.7]],
     "mode_transition_dt_s": 0.5, "accel_psd": 0.3, "jerk_psd": 5.0,
     "position_sigma_m": 2.0, "init_velocity_sigma_m_s": 5.0},
], ids=["no-gate", "no-fade", "fade-at-once", "parameters"])
def test_tracker_parameters(kw):
    """Other TargetTracker parameters carry over (and the divert rule with them)."""
    seq = measured(16, 140, seed0=200)
    outliers(seq, np.random.default_rng(5))
    batch, _, diverted = fly(seq, ahead_s=0.06, **kw)
    assert set(np.flatnonzero(batch.diverted)) == set(diverted)
    if kw.get("gate_prob", 0.9997) is None:
        assert not batch.counters["gated"].any() and not diverted


def test_coherence_threshold():
    """With ``manoeuvre_run=1`` a gated measurement fades iff it is coherent with the
    one before: single displacements swept across the ``_coherent`` bound."""
    seq = measured(16, 80, seed0=300)
    d = np.linspace(5.0, 12.5, 16)  # [m], along (1, 1, 1) / sqrt(3)
    seq.p[50] += d[:, None] / np.sqrt(3.0)
    batch, scalars, diverted = fly(seq, manoeuvre_run=1)
    assert not diverted and not batch.diverted.any()
    faded = set(np.flatnonzero(batch.counters["faded"] == 1))
    assert faded == {b for b in range(16) if scalars[b].counters["faded"] == 1}
    refused = set(np.flatnonzero(batch.counters["gated"] == 1))
    assert faded and refused and not faded & refused  # both sides of the bound


# ------------------------------------------------------------------ construction


def test_construction():
    spec = Spec(position_sigma_m=0.3, velocity_sigma_m_s=0.2)
    batch = BatchIMMTracker.from_measurement_spec(spec, 5, jerk_psd=3.0)
    ref = TargetTracker.from_measurement_spec(spec, jerk_psd=3.0)
    assert batch.n == 5 and batch._ref.position_sigma_m == ref.position_sigma_m == 0.3
    assert batch._ref.velocity_sigma_m_s == 0.2 and batch._ref.jerk_psd == 3.0
    assert set(batch.counters) == set(ref.counters)
    assert batch.t_s.shape == batch.initialised.shape == batch.diverted.shape == (5,)
    assert np.all(np.isnan(batch.t_s)) and not batch.initialised.any()
    p, v, a, P = batch.estimate(0.0)
    assert np.all(np.isnan(P)) and P.shape == (5, 9, 9)
    assert p.shape == v.shape == a.shape == (5, 3)
    with pytest.raises(ValueError, match="IMM"):
        BatchIMMTracker(3, model="cv")
    with pytest.raises(ValueError):
        BatchIMMTracker(3, gate_prob=2.0)  # TargetTracker's own validation
    with pytest.raises(ValueError):
        batch.update(0.0, np.zeros((4, 3)), None, None, np.ones(5, dtype=bool))
    # no run active: nothing happens
    assert not batch.update(0.0, np.zeros((5, 3)), None, None, np.zeros(5, dtype=bool)).any()
    assert not batch.initialised.any()
