"""``PerfectMeasurementBatch`` against ``PerfectMeasurementEstimator`` run by run."""

from __future__ import annotations

import numpy as np

from estimation.target_estimate import (
    PerfectMeasurementBatch,
    PerfectMeasurementEstimator,
    predict,
)


def test_batch_equals_scalar_row_by_row() -> None:
    rng = np.random.default_rng(4)
    n, steps = 12, 60
    batch = PerfectMeasurementBatch(n, tau_s=0.7)
    scalars = [PerfectMeasurementEstimator(tau_s=0.7) for _ in range(n)]
    last = [None] * n
    t = 0.0
    for k in range(steps):
        t += 0.05 if k % 7 else 0.13  # irregular intervals
        p = rng.normal(0.0, 50.0, (n, 3))
        v = rng.normal(0.0, 8.0, (n, 3))
        active = np.ones(n, dtype=bool)
        active[k % n] = k < 20  # some rows stop being fed, as vehicles that finished
        active[3] = k >= 5  # one starts late
        batch.update(t, p, v, active)
        for b in np.flatnonzero(active):
            last[b] = scalars[b].update(t, p[b], v[b])
        rows = np.flatnonzero(batch.seen)
        for t_est in (t, t + 0.02):  # at the update and extrapolated
            bp, bv, ba = batch.estimate(t_est, rows)
            for i, b in enumerate(rows):
                e = predict(last[b], t_est)
                np.testing.assert_allclose(bp[i], e.p_m, rtol=1e-12, atol=1e-12)
                np.testing.assert_allclose(bv[i], e.v_m_s, rtol=1e-12, atol=1e-12)
                np.testing.assert_allclose(ba[i], e.a_m_s2, rtol=1e-12, atol=1e-12)
    assert np.any(np.abs(batch.a_m_s2) > 1.0)  # the low-pass acceleration moved
