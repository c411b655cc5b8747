"""Guidance on the tracker's estimate: noisy, sparse and interrupted target data."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from helpers.paths import ROOT

from companion.campaign.lockstep import fly_batch
from companion.campaign.outcome import fly
from companion.mission.loader import load_mission
from companion.mission.model import MeasurementSpec
from companion.sim.offline import simulate

DEMO = ROOT / "config" / "missions" / "demo.yaml"


def with_measurement(mission, **kw):
    return replace(mission, target=replace(mission.target, measurement=MeasurementSpec(**kw)))


def test_demo_with_2m_noise_intercepts_over_50_seeds():
    """50 seeds in lockstep (companion.campaign.lockstep, equal to the simulator run by
    run: tests/unit/companion/campaign/test_lockstep.py); a diverted run is flown alone."""
    noisy = with_measurement(load_mission(DEMO), rate_hz=20.0, position_sigma_m=2.0,
                             velocity_sigma_m_s=1.0, seed=0)
    seeds = list(range(50))
    batch = fly_batch(noisy, seeds)
    runs = [(fly(noisy, s) if o is None else o)[0] for s, o in zip(seeds, batch, strict=True)]
    assert sum(o is not None for o in batch) >= 40  # the batch flew most of them
    rate = sum(r.intercepted for r in runs) / len(runs)
    assert rate >= 0.95, [r.miss_distance_m for r in runs if not r.intercepted]
    ratios = [r.time_over_oracle for r in runs if r.intercepted]
    assert np.median(ratios) < 1.10


def test_raw_noisy_velocity_is_worse_than_the_tracker():
    demo = load_mission(DEMO)
    m = with_measurement(demo, rate_hz=20.0, position_sigma_m=2.0, velocity_sigma_m_s=3.0,
                         seed=4)
    tracked = simulate(m).vehicles[0]
    raw = simulate(m, estimator="raw").vehicles[0]
    assert tracked.intercepted
    assert (not raw.intercepted) or raw.time_s > tracked.time_s
    # the tracker's velocity error is far below the measurement noise
    res = simulate(m)
    err = [np.linalg.norm(s.target.v_m_s - res.target.v_at(s.k)) for s in res.vehicles[0].steps]
    # measured: 3 m/s per axis, 5.2 m/s in 3-D; the tracker keeps well under a third of it
    assert np.sqrt(np.mean(np.square(err[100:]))) < 1.5


def test_a_5s_dropout_is_flown_on_the_prediction_and_no_nan_reaches_guidance():
    demo = load_mission(DEMO)
    m = with_measurement(demo, rate_hz=10.0, position_sigma_m=1.0, velocity_sigma_m_s=0.5,
                         dropouts_s=((10.0, 15.0),), seed=7)
    res = simulate(m)
    run = res.vehicles[0]
    assert run.intercepted
    for s in run.steps:
        assert np.all(np.isfinite(s.target.p_m)) and np.all(np.isfinite(s.target.v_m_s))
        assert np.all(np.isfinite(s.v_setpoint)) and np.all(np.isfinite(s.C_LOS))
    gap = [s for s in run.steps if 10.1 < s.t_s < 15.0]
    sig = [np.sqrt(np.trace(s.target.P[:3, :3])) for s in gap]
    assert sig[-1] > 3 * sig[0]  # predicted only: the uncertainty grows
    after = [s for s in run.steps if 17.0 < s.t_s < 18.0]
    worst = max(np.linalg.norm(s.target.p_m - res.target.p_at(s.k)) for s in after)
    assert worst < 3.0  # recovered within 2 s of data returning
