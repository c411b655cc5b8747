"""The target measurement model: seeded, reproducible, right noise level, dropouts."""

from __future__ import annotations

import numpy as np
import pytest

from companion.mission.model import MeasurementSpec
from sitl_harness.models.measurement import MeasurementModel
from sitl_harness.models.target import TargetTrajectory


@pytest.fixture
def trajectory() -> TargetTrajectory:
    return TargetTrajectory(np.array([100.0, 50.0, 30.0]), 6.0, 0.05,
                            mu_fn=lambda k, t: 0.1, varpi_fn=lambda k, t: 0.02 * k)


def test_perfect_measurement_is_the_trajectory(trajectory):
    m = MeasurementModel(MeasurementSpec(), trajectory)
    assert m.period_s == 0.05  # every step
    for n in (0, 1, 17, 400):
        s = m.measure(n)
        assert s.t_s == pytest.approx(n * 0.05)
        assert s.p_enu_m == pytest.approx(trajectory.p_at(n), abs=1e-12)
        assert s.v_enu_m_s == pytest.approx(trajectory.v_at(n), abs=1e-12)
        assert np.all(s.position_cov_diag_m2 == 0.0)


def test_reproducible_per_seed_and_independent_of_query_order(trajectory):
    spec = MeasurementSpec(rate_hz=20, position_sigma_m=0.5, velocity_sigma_m_s=0.2, seed=3)
    a, b = MeasurementModel(spec, trajectory), MeasurementModel(spec, trajectory)
    forward = [a.measure(n).p_enu_m for n in range(3000)]
    backward = [b.measure(n).p_enu_m for n in reversed(range(3000))][::-1]
    assert np.array_equal(np.array(forward), np.array(backward))
    other = MeasurementModel(MeasurementSpec(rate_hz=20, position_sigma_m=0.5, seed=4),
                             trajectory)
    assert not np.allclose(other.measure(5).p_enu_m, forward[5])


def test_noise_level_matches_the_sigmas(trajectory):
    spec = MeasurementSpec(rate_hz=10, position_sigma_m=0.8, velocity_sigma_m_s=0.3, seed=11)
    m = MeasurementModel(spec, trajectory)
    n = np.arange(5000)
    err_p = np.array([m.measure(k).p_enu_m - trajectory.position(k * 0.1) for k in n])
    err_v = np.array([m.measure(k).v_enu_m_s - trajectory.v_at(2 * k) for k in n])
    # 15000 draws per quantity: the sample std is within ~1.2 % (1 sigma) of the truth
    assert err_p.std() == pytest.approx(0.8, rel=0.04)
    assert err_v.std() == pytest.approx(0.3, rel=0.04)
    assert np.abs(err_p.mean(axis=0)).max() < 0.05
    assert abs(np.corrcoef(err_p[:-1, 0], err_p[1:, 0])[0, 1]) < 0.05  # white
    assert m.measure(0).position_cov_diag_m2 == pytest.approx([0.64] * 3)


def test_rate_grid_and_due_samples(trajectory):
    m = MeasurementModel(MeasurementSpec(rate_hz=4), trajectory)
    assert m.period_s == 0.25
    assert list(m.due(0.0, 1.0)) == [1, 2, 3, 4]
    assert list(m.due(1.0, 1.1)) == []
    assert m.index_at(0.7499999999) == 3  # grid times are not lost to rounding
    assert m.latest(0.6).t_s == pytest.approx(0.5)


def test_dropouts_are_closed_intervals_of_engagement_time(trajectory):
    spec = MeasurementSpec(rate_hz=10, dropouts_s=((1.0, 1.5),), seed=0)
    m = MeasurementModel(spec, trajectory, extra_dropouts_s=[(3.0, 3.2)])
    present = [n for n in range(50) if m.measure(n) is not None]
    missing = sorted(set(range(50)) - set(present))
    assert missing == [10, 11, 12, 13, 14, 15, 30, 31, 32]
    assert m.measure(-1) is None


def test_bad_rate_is_refused(trajectory):
    with pytest.raises(ValueError, match="rate_hz"):
        MeasurementModel(MeasurementSpec(rate_hz=0.0), trajectory)
