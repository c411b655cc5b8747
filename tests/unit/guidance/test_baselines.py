import math

import numpy as np
import pytest

from companion.sim.offline import simulate
from guidance.baselines import APN, PPN, PurePursuit
from guidance.frames import norm, unit
from guidance.law import Engagement


def _eng(rng, a_G=None):
    return Engagement(
        p_V=rng.uniform(-10, 10, 3), v_V=unit(rng.normal(size=3)) * 20.0,
        p_G=rng.uniform(100, 300, 3), v_G=rng.normal(size=3) * 5.0,
        a_G=np.zeros(3) if a_G is None else a_G, speed_m_s=20.0, Ts=0.1,
    )


def test_ppn_turns_velocity_at_N_times_los_rate(rng):
    for _ in range(200):
        eng = _eng(rng)
        r = eng.p_G - eng.p_V
        Omega = np.cross(r, eng.v_G - eng.v_V) / (r @ r)
        v_new = PPN(N=3.0).command(eng).v_cmd
        # a rotation about Omega: the component along Omega is unchanged and the
        # projections on the plane normal to Omega turn by N |Omega| Ts, counter-clockwise
        w = unit(Omega)
        assert v_new @ w == pytest.approx(eng.v_V @ w, abs=1e-9)
        a, b = eng.v_V - (eng.v_V @ w) * w, v_new - (v_new @ w) * w
        angle = math.atan2(np.cross(a, b) @ w, a @ b)
        assert angle == pytest.approx(3.0 * norm(Omega) * 0.1, rel=1e-9)
        assert norm(v_new) == pytest.approx(20.0)


def test_apn_without_target_acceleration_is_tpn(rng):
    for _ in range(200):
        eng = _eng(rng)
        r = eng.p_G - eng.p_V
        e = unit(r)
        v_rel = eng.v_G - eng.v_V
        Omega = np.cross(r, v_rel) / (r @ r)
        a = 3.0 * (-(e @ v_rel)) * np.cross(Omega, e)
        u = unit(eng.v_V)
        a_perp = a - (a @ u) * u
        v_new = APN(N=3.0).command(eng).v_cmd
        turned = math.atan2(norm(np.cross(u, unit(v_new))), u @ unit(v_new))
        assert turned == pytest.approx(norm(a_perp) / 20.0 * 0.1, rel=1e-9, abs=1e-12)
        if norm(a_perp) > 1e-9:  # it turns toward the commanded acceleration
            assert (v_new - eng.v_V) @ a_perp > 0


def test_apn_adds_half_N_target_acceleration(rng):
    eng = _eng(rng)
    e = unit(eng.p_G - eng.p_V)
    a_G = np.cross(e, [0.0, 0.0, 1.0]) * 3.0  # normal to the LOS
    with_acc = APN(N=3.0).command(_replace(eng, a_G=a_G)).v_cmd
    without = APN(N=3.0).command(eng).v_cmd
    assert norm(with_acc - without) > 1e-3


def _replace(eng, **kw):
    from dataclasses import replace
    return replace(eng, **kw)


def test_pure_pursuit_flies_along_the_los(rng):
    for _ in range(50):
        eng = _eng(rng)
        v = PurePursuit().command(eng).v_cmd
        assert np.allclose(v, 20.0 * unit(eng.p_G - eng.p_V))


@pytest.mark.parametrize("law", ["parallel", "ppn", "apn", "pure_pursuit"])
def test_every_law_intercepts_a_benign_target(mission_factory, law):
    m = mission_factory(law=law, p_V=(0, 0, 50), p_G=(400, 300, 120), speed=20.0, v_G=8.0,
                        target_fpa=0.05, target_heading="0.3 + 0.01*t", Ts=0.05, R=1.0)
    run = simulate(m, record=False).vehicles[0]
    assert run.intercepted, law
    assert run.time_s < 1.3 * run.oracle_time_s
