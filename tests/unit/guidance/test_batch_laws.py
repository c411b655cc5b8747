"""The batch form of every guidance law equals its one-engagement form row by row.

Random geometries cover feasible and infeasible parallel navigation, LOS shaping (with
the commanded direction opposite the LOS), the predictive option, PPN / APN with a
zero LOS rate, a vehicle at standstill and a vehicle on the target.
"""

from __future__ import annotations

import numpy as np
import pytest

from guidance.baselines import APN, PPN, PurePursuit
from guidance.law import Engagement
from guidance.parallel import ParallelNavigation


def _batch(rng: np.random.Generator, n: int) -> Engagement:
    p_V = rng.normal(0.0, 200.0, (n, 3))
    p_G = p_V + rng.normal(0.0, 150.0, (n, 3))
    v_V = rng.normal(0.0, 8.0, (n, 3))
    v_G = rng.normal(0.0, 9.0, (n, 3))
    a_G = rng.normal(0.0, 1.5, (n, 3))
    p_G[0] = p_V[0]  # on the target
    v_V[1] = 0.0  # standstill: the law falls back to the LOS direction
    v_G[2] = v_V[2]  # zero relative velocity: no LOS rate
    v_G[3] = 40.0 * v_G[3] / np.linalg.norm(v_G[3])  # far too fast: infeasible
    return Engagement(p_V=p_V, v_V=v_V, p_G=p_G, v_G=v_G, a_G=a_G, speed_m_s=12.0,
                      Ts=0.05, k=37, t_s=1.85)


def _row(eng: Engagement, b: int) -> Engagement:
    return Engagement(p_V=eng.p_V[b], v_V=eng.v_V[b], p_G=eng.p_G[b], v_G=eng.v_G[b],
                      a_G=eng.a_G[b], speed_m_s=eng.speed_m_s, Ts=eng.Ts, k=eng.k,
                      t_s=eng.t_s)


LAWS = {
    "parallel": ParallelNavigation(),
    "parallel_predictive": ParallelNavigation(predictive=True),
    "parallel_shaped": ParallelNavigation(los_pitch=lambda k, t: 0.3,
                                          los_yaw=lambda k, t: 0.01 * t - 2.0),
    "parallel_shaped_yaw_only": ParallelNavigation(los_yaw=lambda k, t: 1.0),
    "ppn": PPN(N=3.0),
    "apn": APN(N=4.0),
    "pure_pursuit": PurePursuit(),
}


@pytest.mark.parametrize("name", sorted(LAWS))
def test_batch_equals_rows(name: str) -> None:
    law = LAWS[name]
    eng = _batch(np.random.default_rng(7), 400)
    v_cmd, ok = law.command_batch(eng)
    assert v_cmd.shape == (400, 3) and ok.shape == (400,)
    feasible = 0
    for b in range(400):
        one = law.command(_row(eng, b))
        np.testing.assert_allclose(v_cmd[b], one.v_cmd, rtol=1e-12, atol=1e-12,
                                   err_msg=f"{name} row {b}")
        assert bool(ok[b]) == one.feasible, (name, b)
        feasible += one.feasible
    if name.startswith("parallel"):  # both branches were exercised
        assert 0 < feasible < 400


def test_shaping_opposite_los_matches() -> None:
    """Commanded LOS straight opposite the current one: the degenerate t_hat branch."""
    p_V = np.array([[0.0, 0.0, 0.0], [5.0, 5.0, 0.0]])
    p_G = np.array([[100.0, 0.0, 0.0], [5.0, 5.0, 80.0]])
    eng = Engagement(p_V=p_V, v_V=np.array([[5.0, 0, 0], [0, 0, 5.0]]), p_G=p_G,
                     v_G=np.array([[1.0, 0, 0], [0.0, 0.5, 0]]), a_G=np.zeros((2, 3)),
                     speed_m_s=12.0, Ts=0.1, k=0, t_s=0.0)
    law = ParallelNavigation(los_pitch=lambda k, t: 0.0, los_yaw=lambda k, t: np.pi)
    law_up = ParallelNavigation(los_pitch=lambda k, t: -np.pi / 2)
    for lw in (law, law_up):
        v_cmd, _ = lw.command_batch(eng)
        for b in range(2):
            np.testing.assert_allclose(v_cmd[b], lw.command(_row(eng, b)).v_cmd,
                                       rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_table1_batch_equals_rows(case: int) -> None:
    """The literal Table 1 branches (eqs 14-17, 21-22) over a batch, infeasible rows
    (arcsin argument > 1) included, equal the one-engagement evaluation."""
    law = ParallelNavigation(case=case, negative_speed=case > 2)
    eng = _batch(np.random.default_rng(case), 400)
    v_cmd, ok = law.command_batch(eng)
    for b in range(400):
        one = law.command(_row(eng, b))
        np.testing.assert_allclose(v_cmd[b], one.v_cmd, rtol=1e-12, atol=1e-11,
                                   err_msg=f"case {case} row {b}")
        assert bool(ok[b]) == one.feasible, (case, b)
    assert 0 < ok.sum() < 400
    # the branches are one law: the vector form's velocity where feasible
    v_vec, ok_vec = ParallelNavigation().command_batch(eng)
    both = ok & ok_vec
    np.testing.assert_allclose(v_cmd[both], v_vec[both], rtol=1e-9, atol=1e-9)


def test_table1_batch_refuses_unknown_case() -> None:
    from guidance.parallel import table1_velocity_batch

    with pytest.raises(ValueError, match="cases 1-4"):
        table1_velocity_batch(5, np.ones((2, 3)) / np.sqrt(3), np.zeros((2, 3)), 10.0)
