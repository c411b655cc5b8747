"""The numpy batch twins against their scalar functions, run by run.

``apply_limits_batch``, ``advance_batch`` and ``step_approach_batch`` exist for campaigns
that fly B runs in lockstep; the scalar functions stay the daemon's per-step path. Each
twin must give the scalar function's numbers row by row, on random inputs that mix every
branch. The hand cases at the end pin the numbers themselves, so that a broken scalar
function cannot make a twin pass by agreeing with it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from guidance.frames import direction, wrap_pi
from guidance.intercept import step_approach, step_approach_batch
from guidance.limits import (
    _EPS_REL,
    BEHIND_BAND_RAD,
    MU_MAX_RAD,
    FlightBatch,
    FlightState,
    RateLimits,
    _wrap_pi_exact,
    apply_limits,
    apply_limits_batch,
)
from sitl_harness.models.vehicle import (
    VehicleDynamics,
    VehicleState,
    advance,
    advance_batch,
)

TOL = {"rtol": 1e-12, "atol": 1e-12}
INF = math.inf

LIMITS = {
    "finite": RateLimits(0.5, 12.0, 0.4, 0.6),
    "tight": RateLimits(0.1, 6.0, 0.05, 0.08),
    "M1_only": RateLimits(0.2, 15.0, 0.5, INF),
    "M2_only": RateLimits(0.2, 15.0, INF, 0.3),
    "no_rates": RateLimits(0.5, 10.0, INF, INF),
    "no_v_max": RateLimits(0.3, INF, 0.7, 0.9),
    "all_inf": RateLimits(0.0, INF, INF, INF),
}
TS = 0.1


def _v_hi(lim: RateLimits) -> float:
    return lim.v_max_m_s if math.isfinite(lim.v_max_m_s) else 20.0


def _random_case(rng: np.random.Generator, lim: RateLimits, Ts: float,
                 n: int) -> tuple[list[FlightState], np.ndarray]:
    """``n`` (flown state, command) rows mixing every regime of ``apply_limits``."""
    vmax = _v_hi(lim)
    eps = _EPS_REL * max(lim.v_max_m_s if math.isfinite(lim.v_max_m_s) else 1.0, 1.0)
    m1ts = lim.M1_rad_s * Ts if math.isfinite(lim.M1_rad_s) else 0.3
    m2ts = lim.M2_rad_s * Ts if math.isfinite(lim.M2_rad_s) else 0.3
    states, cmds = [], []
    for _ in range(n):
        # the flown state
        kind_v = rng.integers(0, 6)
        if kind_v == 0:  # standstill: at v_min, clipped up to it, or below it
            v = float(rng.choice([lim.v_min_m_s, lim.v_min_m_s + eps,
                                  lim.v_min_m_s + 2 * eps, 0.5 * lim.v_min_m_s]))
        else:
            v = float(rng.uniform(lim.v_min_m_s + 0.01, vmax))
        kind_mu = rng.integers(0, 6)
        if kind_mu == 0:  # in the zenith band
            mu = float(rng.choice([-1.0, 1.0]) * rng.uniform(MU_MAX_RAD, math.pi / 2))
        elif kind_mu == 1:  # exactly vertical, or on the band's edge
            mu = float(rng.choice([math.pi / 2, -math.pi / 2, MU_MAX_RAD, -MU_MAX_RAD,
                                   MU_MAX_RAD - 1e-3]))
        else:
            mu = float(rng.uniform(-1.3, 1.3))
        if rng.random() < 0.1:  # on the wrap boundary
            varpi = float(rng.choice([math.pi, -math.pi + 1e-15, 0.0, math.pi / 2]))
        else:
            varpi = float(rng.uniform(-math.pi, math.pi))
        turn = float(rng.choice([-1.0, 0.0, 1.0]))
        state = FlightState(v, mu, varpi, turn)

        # the command
        speed = float(rng.choice([rng.uniform(0.0, 2.0 * vmax),  # clipped both sides
                                  rng.uniform(lim.v_min_m_s, vmax),
                                  0.5 * lim.v_min_m_s, 3.0 * vmax]))
        kind = rng.integers(0, 12)
        if kind == 0:  # ordinary
            c = rng.normal(size=3) * speed
        elif kind == 1:  # within BEHIND_BAND_RAD of straight behind (or exactly)
            off = float(rng.choice([0.0, rng.uniform(-1, 1) * BEHIND_BAND_RAD,
                                    BEHIND_BAND_RAD * 1.01, -BEHIND_BAND_RAD * 1.01]))
            c = speed * direction(float(rng.uniform(-0.5, 0.5)), varpi + math.pi + off)
        elif kind == 2:  # near vertical: below and above the heading-hold threshold
            h = float(rng.choice([1e-13, 5e-13, 1e-11, 1e-6, 1e-3]))
            a = rng.uniform(-math.pi, math.pi)
            c = speed * np.array([h * math.cos(a), h * math.sin(a),
                                  float(rng.choice([-1.0, 1.0]))])
        elif kind == 3:  # exactly vertical
            c = np.array([0.0, 0.0, float(rng.choice([-1.0, 1.0])) * speed])
        elif kind == 4:  # zero
            c = np.zeros(3)
        elif kind == 5:  # a small change, within the rate bounds
            c = speed * direction(mu + float(rng.uniform(-1, 1)) * 0.9 * m1ts,
                                  varpi + float(rng.uniform(-1, 1)) * 0.9 * m2ts)
        elif kind == 6:  # a change just beyond the rate bounds
            c = speed * direction(float(np.clip(mu + rng.choice([-1, 1]) * 1.5 * m1ts,
                                                -1.5, 1.5)),
                                  varpi + float(rng.choice([-1, 1])) * 1.5 * m2ts)
        elif kind == 7:  # into the zenith band
            c = speed * direction(float(rng.choice([-1, 1]) * rng.uniform(MU_MAX_RAD, 1.5707)),
                                  float(rng.uniform(-math.pi, math.pi)))
        elif kind == 8:  # straight back along the flown direction (great-circle fallback)
            c = -speed * direction(mu, varpi)
        elif kind == 9:  # over the top: up and behind
            c = speed * direction(float(rng.uniform(0.5, 1.4)), varpi + math.pi)
        elif kind == 10:  # the flown direction itself (no change)
            c = speed * direction(mu, varpi)
        else:  # heading exactly +-pi / 0 / pi/2 away, level
            c = speed * direction(0.0, varpi + float(rng.choice([math.pi, -math.pi,
                                                                 math.pi / 2, 0.0])))
        if kind != 4 and speed == 0.0:
            c = np.zeros(3)
        states.append(state)
        cmds.append(np.asarray(c, dtype=float))
    return states, np.array(cmds)


def _assert_rows(batch: FlightBatch, rows: list[FlightState]) -> None:
    ref = FlightBatch.stack(rows)
    for name in ("v_m_s", "mu_rad", "varpi_rad", "turn_sign"):
        # raw angles, not modulo 2 pi: the twin must wrap onto (-pi, pi] exactly as the
        # scalar does (a pi / -pi disagreement fails here)
        np.testing.assert_allclose(getattr(batch, name), getattr(ref, name), **TOL,
                                   err_msg=name)
    assert np.all(batch.varpi_rad > -math.pi) and np.all(batch.varpi_rad <= math.pi)
    np.testing.assert_allclose(batch.velocity, ref.velocity, **TOL)


# --- apply_limits_batch ------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(LIMITS))
@pytest.mark.parametrize("Ts", [TS, 1.0])
def test_apply_limits_batch_matches_scalar_row_by_row(name, Ts):
    lim = LIMITS[name]
    rng = np.random.default_rng([sorted(LIMITS).index(name), int(Ts * 10)])
    states, cmds = _random_case(rng, lim, Ts, 3000)
    out = [apply_limits(s, c, lim, Ts) for s, c in zip(states, cmds, strict=True)]
    batch, active = apply_limits_batch(FlightBatch.stack(states), cmds, lim, Ts)
    _assert_rows(batch, [o[0] for o in out])
    np.testing.assert_array_equal(active, [o[1].any for o in out])
    if lim.rate_limited:  # the mix really reached the branches
        flags = [o[1] for o in out]
        assert sum(f.zenith for f in flags) > 100
        assert sum(f.speed for f in flags) > 100
        assert sum(not f.any for f in flags) > 100
        if math.isfinite(lim.M2_rad_s):
            assert sum(f.M2 for f in flags) > 100


def test_apply_limits_batch_fed_back_over_many_steps():
    """Lockstep flight: the batch's own output is its next input, like a campaign."""
    lim = LIMITS["finite"]
    rng = np.random.default_rng(7)
    states, _ = _random_case(rng, lim, TS, 200)
    batch = FlightBatch.stack(states)
    target = rng.normal(size=(200, 3)) * 8.0
    for k in range(60):
        cmds = target if k % 3 else -target  # turn back and forth, through the behind band
        out = [apply_limits(s, c, lim, TS) for s, c in zip(states, cmds, strict=True)]
        states = [o[0] for o in out]
        batch, active = apply_limits_batch(batch, cmds, lim, TS)
        _assert_rows(batch, states)
        np.testing.assert_array_equal(active, [o[1].any for o in out])


def test_wrap_matches_the_scalar_wrap_pi_exactly():
    pi = math.pi
    special = [pi, -pi, 3 * pi, -3 * pi, 2 * pi, -2 * pi, 0.0, -0.0, pi / 2, -pi / 2,
               np.nextafter(pi, 4.0), np.nextafter(-pi, -4.0), np.nextafter(pi, 0.0),
               np.nextafter(-pi, 0.0), 5 * pi, 7 * pi, 1e3, -1e3, 1e-300]
    rng = np.random.default_rng(3)
    a = np.concatenate([special, rng.uniform(-20, 20, 20000),
                        rng.integers(-9, 10, 2000) * pi / 2])
    got = _wrap_pi_exact(a)
    want = np.array([float(wrap_pi(float(x))) for x in a])
    np.testing.assert_array_equal(got, want)  # bit for bit, like math.remainder
    assert _wrap_pi_exact(np.array([-pi]))[0] == pi
    assert np.all((got > -pi) & (got <= pi))


def test_flight_batch_stack_at_and_velocity():
    rows = [FlightState(3.0, 0.2, -1.0, 1.0), FlightState(0.0, -1.5, math.pi, 0.0),
            FlightState(9.5, math.pi / 2, 0.3, -1.0)]
    batch = FlightBatch.stack(rows)
    assert batch.v_m_s.shape == (3,) and batch.velocity.shape == (3, 3)
    assert [batch.at(b) for b in range(3)] == rows
    assert type(batch.at(0).mu_rad) is float
    np.testing.assert_allclose(batch.velocity, [r.velocity for r in rows], **TOL)
    sub = batch.take(np.array([2, 0]))
    assert [sub.at(0), sub.at(1)] == [rows[2], rows[0]]
    assert batch.take(np.array([False, True, False])).at(0) == rows[1]
    moved = FlightBatch.stack([FlightState(1.0, 0.1, 0.2, 1.0), FlightState(2.0, 0.3, 0.4)])
    put = batch.put(np.array([2, 0]), moved)
    assert [put.at(b) for b in range(3)] == [moved.at(1), rows[1], moved.at(0)]
    assert [batch.at(b) for b in range(3)] == rows  # put returns a copy


# --- advance_batch -----------------------------------------------------------------------

DYNAMICS = {
    "ideal": VehicleDynamics(LIMITS["finite"]),
    "tau": VehicleDynamics(LIMITS["finite"], time_constant_s=0.4),
    "accel": VehicleDynamics(LIMITS["finite"], max_accel_m_s2=6.0),
    "tau_accel": VehicleDynamics(LIMITS["M2_only"], time_constant_s=0.25, max_accel_m_s2=3.0),
    "accel_unlimited_rates": VehicleDynamics(LIMITS["all_inf"], max_accel_m_s2=20.0),
}


@pytest.mark.parametrize("name", sorted(DYNAMICS))
def test_advance_batch_matches_scalar_row_by_row(name):
    dyn = DYNAMICS[name]
    rng = np.random.default_rng([100, sorted(DYNAMICS).index(name)])
    B = 1500
    states, cmds = _random_case(rng, dyn.limits, TS, B)
    p = rng.normal(size=(B, 3)) * 100.0
    # actual velocity lags the flown command (or equals it)
    v = np.array([s.velocity for s in states]) + rng.normal(size=(B, 3)) * rng.choice(
        [0.0, 0.5, 5.0], size=(B, 1))
    flight = FlightBatch.stack(states)
    for _ in range(5):
        v_before = v
        ref = [advance(VehicleState(p[b], v[b], flight.at(b)), cmds[b], TS, dyn)
               for b in range(B)]
        p, v, flight = advance_batch(p, v, flight, cmds, TS, dyn)
        np.testing.assert_allclose(p, [r.p_m for r in ref], **TOL)
        np.testing.assert_allclose(v, [r.v_m_s for r in ref], **TOL)
        _assert_rows(flight, [r.flight for r in ref])
        cmds = cmds + rng.normal(size=(B, 3))
    if dyn.max_accel_m_s2 is not None:  # the acceleration bound was active somewhere
        dv = np.linalg.norm(v - v_before, axis=1)
        cap = dyn.max_accel_m_s2 * TS
        assert np.sum(np.isclose(dv, cap, rtol=1e-12)) > 100 and np.all(dv <= cap * (1 + 1e-12))


# --- step_approach_batch -----------------------------------------------------------------


@pytest.mark.parametrize("Ts", [0.1, 1.0])
@pytest.mark.parametrize("R", [0.5, 3.0])
def test_step_approach_batch_matches_scalar_row_by_row(Ts, R):
    rng = np.random.default_rng(int(Ts * 10 + R * 100))
    B = 4000
    r0 = rng.normal(size=(B, 3)) * rng.choice([0.3 * R, 2 * R, 20 * R], size=(B, 1))
    kind = rng.integers(0, 5, size=B)
    r1 = r0 + rng.normal(size=(B, 3)) * rng.choice([R, 10 * R], size=(B, 1))
    r1[kind == 0] = r0[kind == 0]  # ww == 0
    through = kind == 1  # straight through the sphere's middle: a mid-step capture
    r1[through] = -r0[through] * rng.uniform(0.5, 2.0, size=(through.sum(), 1))
    r1[kind == 2] = r0[kind == 2] * 3.0  # moving away
    ref = [step_approach(r0[b], r1[b], Ts, R) for b in range(B)]
    closest, capture = step_approach_batch(r0, r1, Ts, R)
    np.testing.assert_allclose(closest, [a.closest_m for a in ref], **TOL)
    want = np.array([np.nan if a.capture_s is None else a.capture_s for a in ref])
    np.testing.assert_array_equal(np.isnan(capture), np.isnan(want))
    np.testing.assert_allclose(capture, want, **TOL)  # NaNs compare equal
    # every outcome occurred
    assert np.sum(want == 0.0) > 50  # captured at the start
    assert np.sum((want > 0.0) & (want < Ts)) > 50  # mid-step
    assert np.sum(np.isnan(want)) > 50  # none
    assert np.sum((kind == 0) & np.isnan(want)) > 10 and np.sum((kind == 0) & (want == 0)) > 10


# --- hand cases: the numbers themselves ---------------------------------------------------


def _one(state: FlightState, c, lim: RateLimits, Ts: float) -> tuple[FlightState, bool]:
    batch, active = apply_limits_batch(FlightBatch.stack([state]), np.array([c], float),
                                       lim, Ts)
    return batch.at(0), bool(active[0])


def test_hand_m2_clipping_turns_exactly_M2_Ts():
    lim = RateLimits(0.1, 10.0, INF, 0.2)
    new, active = _one(FlightState(5.0, 0.0, 0.0), 5.0 * direction(0.0, 1.0), lim, 0.5)
    assert new.varpi_rad == 0.1 and new.turn_sign == 1.0 and active
    right, _ = _one(FlightState(5.0, 0.0, 0.0), 5.0 * direction(0.0, -1.0), lim, 0.5)
    assert right.varpi_rad == -0.1 and right.turn_sign == -1.0


def test_hand_m1_clipping_climbs_exactly_M1_Ts():
    lim = RateLimits(0.1, 10.0, 0.25, INF)
    new, active = _one(FlightState(5.0, 0.0, 0.7), 5.0 * direction(1.0, 0.7), lim, 0.4)
    assert new.mu_rad == 0.1 and math.isclose(new.varpi_rad, 0.7) and active


def test_hand_behind_band_keeps_the_turn_sign():
    lim = RateLimits(0.1, 10.0, INF, 0.01)
    c = direction(0.0, math.pi - 0.01)  # slightly left of straight behind
    right, _ = _one(FlightState(5.0, 0.0, 0.0, -1.0), c, lim, 1.0)
    fresh, _ = _one(FlightState(5.0, 0.0, 0.0, 0.0), c, lim, 1.0)
    assert right.varpi_rad == -0.01 and fresh.varpi_rad == 0.01


def test_hand_zero_vertical_standstill_speed_and_unlimited():
    lim = RateLimits(0.1, 10.0, 1.0, 1.0)
    eps = _EPS_REL * 10.0
    zero, active = _one(FlightState(5.0, 0.2, 1.3, -1.0), [0, 0, 0], lim, 0.1)
    assert (zero.mu_rad, zero.varpi_rad, zero.turn_sign) == (0.2, 1.3, -1.0)
    assert zero.v_m_s == 0.1 + eps and active
    up, _ = _one(FlightState(5.0, 0.2, 1.3), [0, 0, 8.0], lim, 0.1)
    assert up.varpi_rad == 1.3 and math.isclose(up.mu_rad, 0.3)
    fast, active = _one(FlightState(5.0, 0.2, 1.3), 50 * direction(0.2, 1.3), lim, 0.1)
    assert fast.v_m_s == 10.0 - eps and active
    # from standstill the angles jump to the command's at once
    hover, active = _one(FlightState(0.1, 0.0, 0.0), 8 * direction(0.4, 2.5), lim, 0.1)
    assert math.isclose(hover.mu_rad, 0.4) and math.isclose(hover.varpi_rad, 2.5)
    assert not active
    free, active = _one(FlightState(3.0, 0.3, -2.0), [-4.0, 7.0, 9.0],
                        RateLimits(0.1, 100.0, INF, INF), 0.05)
    np.testing.assert_allclose(free.velocity, [-4.0, 7.0, 9.0], rtol=1e-12)
    assert not active


def test_hand_zenith_great_circle_step_and_straight_behind():
    lim = RateLimits(0.1, 10.0, 0.3, 0.3)
    mu0 = math.radians(89.0)  # 1 deg from the zenith; M1 Ts = 0.03 rad takes it over
    prev = FlightState(5.0, mu0, 0.0)
    new, active = _one(prev, 5.0 * direction(math.radians(60.0), math.pi), lim, 0.1)
    ang = math.acos(direction(mu0, 0.0) @ direction(new.mu_rad, new.varpi_rad))
    assert math.isclose(ang, 0.03, rel_tol=1e-9) and active
    assert math.isclose(new.varpi_rad, math.pi, rel_tol=1e-12)  # over the top: flipped
    assert math.isclose(new.mu_rad, math.pi - mu0 - 0.03, rel_tol=1e-12)
    # straight behind: pitch up through the vertical plane by M1 Ts
    back, _ = _one(prev, -5.0 * direction(mu0, 0.0), lim, 0.1)
    assert math.isclose(back.mu_rad, math.pi - mu0 - 0.03, rel_tol=1e-12)
    assert back.varpi_rad == math.pi
    # an exactly vertical result holds the heading
    vert, _ = _one(FlightState(5.0, math.radians(89.0), 0.7), [0, 0, 5.0], lim, 0.1)
    assert vert.mu_rad == math.pi / 2 and vert.varpi_rad == 0.7


def test_hand_advance_batch_dynamics():
    lim = RateLimits(0.1, 10.0, INF, INF)
    flight = FlightBatch.stack([FlightState(2.0, 0.0, 0.0)])
    p, v, sp = np.zeros((1, 3)), np.array([[2.0, 0.0, 0.0]]), np.array([[0.0, 4.0, 0.0]])
    p1, v1, f1 = advance_batch(p, v, flight, sp, 0.5, VehicleDynamics(lim))
    np.testing.assert_allclose(p1, [[0.0, 2.0, 0.0]], atol=1e-15)
    np.testing.assert_allclose(v1, sp, atol=1e-15)
    assert math.isclose(f1.v_m_s[0], 4.0)
    _, v1, _ = advance_batch(p, v, flight, sp, 0.5, VehicleDynamics(lim, time_constant_s=0.5))
    np.testing.assert_allclose(v1, sp + (v - sp) * math.exp(-1.0), atol=1e-14)
    p1, v1, _ = advance_batch(p, v, flight, sp, 0.5, VehicleDynamics(lim, max_accel_m_s2=1.0))
    assert math.isclose(float(np.linalg.norm(v1 - v)), 0.5, rel_tol=1e-12)
    np.testing.assert_allclose(p1, 0.25 * (v + v1), atol=1e-15)


def test_hand_step_approach_batch():
    r0 = np.array([[10.0, 0, 0], [0.5, 0, 0], [10.0, 5.0, 0], [10.0, 0, 0], [0.2, 0, 0]])
    r1 = np.array([[-10.0, 0, 0], [3.0, 0, 0], [-10.0, 5.0, 0], [10.0, 0, 0], [0.2, 0, 0]])
    closest, capture = step_approach_batch(r0, r1, 1.0, 1.0)
    np.testing.assert_allclose(closest, [0.0, 0.5, 5.0, 10.0, 0.2], atol=1e-15)
    np.testing.assert_allclose(capture, [0.45, 0.0, np.nan, np.nan, 0.0], atol=1e-15)
