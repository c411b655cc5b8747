import itertools
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.frames import direction, wrap_pi
from guidance.limits import MU_MAX_RAD, FlightState, RateLimits, apply_limits, canonical_angles

finite = st.floats(-1e3, 1e3, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(
    cmds=st.lists(st.tuples(finite, finite, finite), min_size=1, max_size=40),
    M1=st.floats(0.01, 3.0), M2=st.floats(0.01, 3.0), Ts=st.floats(0.01, 1.0),
    v_min=st.floats(0.0, 5.0), dv=st.floats(0.5, 50.0),
)
def test_limits_never_exceeded(cmds, M1, M2, Ts, v_min, dv):
    lim = RateLimits(v_min, v_min + dv, M1, M2)
    state = FlightState(v_min + dv / 2, 0.1, 3.0)
    for c in cmds:
        new, flags = apply_limits(state, np.array(c), lim, Ts)
        assert lim.v_min_m_s < new.v_m_s < lim.v_max_m_s
        at_rest = state.v_m_s <= lim.v_min_m_s + 1e-6 * max(lim.v_max_m_s, 1.0)
        if at_rest:  # rule 6: from standstill the angles are free
            pass
        elif flags.zenith:  # within 5 deg of vertical: the direction turns by <= M1 Ts
            cos_a = direction(state.mu_rad, state.varpi_rad) @ direction(new.mu_rad,
                                                                         new.varpi_rad)
            assert math.acos(min(1.0, cos_a)) <= M1 * Ts * (1 + 1e-9) + 1e-9
            assert max(abs(state.mu_rad), abs(new.mu_rad),
                       abs(math.atan2(c[2], math.hypot(c[0], c[1])))) >= MU_MAX_RAD - 1e-9
        else:  # eq (3) literally
            assert abs(new.mu_rad - state.mu_rad) <= M1 * Ts * (1 + 1e-12)
            assert abs(float(wrap_pi(new.varpi_rad - state.varpi_rad))) <= (
                M2 * Ts * (1 + 1e-12) + 1e-15)
        assert -math.pi < new.varpi_rad <= math.pi
        assert np.all(np.isfinite(new.velocity))
        state = new


def test_heading_wraps_the_short_way():
    lim = RateLimits(0.1, 10.0, math.inf, math.radians(5.0))
    state = FlightState(5.0, 0.0, math.radians(170.0))
    new, flags = apply_limits(state, 5.0 * direction(0.0, math.radians(-170.0)), lim, 1.0)
    assert math.isclose(math.degrees(new.varpi_rad), 175.0)
    assert flags.M2
    new2, _ = apply_limits(new, 5.0 * direction(0.0, math.radians(-170.0)), lim, 1.0)
    assert math.isclose(math.degrees(new2.varpi_rad), 180.0)
    new3, _ = apply_limits(new2, 5.0 * direction(0.0, math.radians(-170.0)), lim, 1.0)
    assert math.isclose(math.degrees(new3.varpi_rad), -175.0)


def test_command_behind_keeps_previous_turn_sign():
    lim = RateLimits(0.1, 10.0, math.inf, 0.01)
    state = FlightState(5.0, 0.0, 0.0, turn_sign=-1.0)
    # slightly left of straight behind: the short way is left, but we were turning right
    new, _ = apply_limits(state, direction(0.0, math.pi - 0.01), lim, 1.0)
    assert new.varpi_rad < 0.0
    fresh, _ = apply_limits(FlightState(5.0, 0.0, 0.0), direction(0.0, math.pi - 0.01), lim, 1.0)
    assert fresh.varpi_rad > 0.0


def test_vertical_and_zero_commands_hold_angles():
    lim = RateLimits(0.1, 10.0, 1.0, 1.0)
    state = FlightState(5.0, 0.2, 1.3)
    up, _ = apply_limits(state, np.array([0.0, 0.0, 8.0]), lim, 0.1)
    assert math.isclose(up.varpi_rad, 1.3) and math.isclose(up.mu_rad, 0.3)
    zero, _ = apply_limits(state, np.zeros(3), lim, 0.1)
    assert (zero.mu_rad, zero.varpi_rad) == (0.2, 1.3)
    assert math.isclose(zero.v_m_s, 0.1, rel_tol=1e-6)


def test_near_zenith_is_safe_and_can_go_over_the_top():
    lim = RateLimits(0.1, 10.0, 0.3, 0.3)
    state = FlightState(5.0, math.radians(86.0), 0.0)  # climbing almost vertically
    target = direction(math.radians(60.0), math.pi)  # up and behind: over the top
    mus, varpis = [], []
    for _ in range(200):
        state, _flags = apply_limits(state, 5.0 * target, lim, 0.1)
        mus.append(state.mu_rad)
        varpis.append(state.varpi_rad)
        assert np.all(np.isfinite(state.velocity))
    # it pitched through the vertical (the heading flipped once) and reached the command
    assert max(mus) > math.radians(89.0)
    assert np.allclose(state.velocity, 5.0 * target, atol=1e-6)
    assert sum(abs(float(wrap_pi(b - a))) > 3.0 for a, b in itertools.pairwise(varpis)) == 1


def test_unlimited_passes_command_through(rng):
    lim = RateLimits(0.1, 100.0, math.inf, math.inf)
    for _ in range(200):
        c = rng.normal(size=3) * 20
        new, flags = apply_limits(FlightState(3.0, 0.3, -2.0), c, lim, 0.05)
        assert np.allclose(new.velocity, c, rtol=1e-8) and not flags.any


def test_canonical_angles_preserve_velocity(rng):
    for _ in range(500):
        v, mu, varpi = rng.uniform(-50, 50), rng.uniform(-4, 4), rng.uniform(-7, 7)
        v2, mu2, varpi2 = canonical_angles(v, mu, varpi)
        assert v2 >= 0 and abs(mu2) <= math.pi / 2 + 1e-12
        assert np.allclose(v * direction(mu, varpi), v2 * direction(mu2, varpi2), atol=1e-9)


def test_rate_bounds_start_once_the_vehicle_moves():
    lim = RateLimits(0.5, 10.0, 0.1, 0.1)
    hover = FlightState(0.01, 0.0, 0.0)
    c = 8.0 * direction(0.4, 2.5)
    new, flags = apply_limits(hover, c, lim, 0.1)
    assert np.allclose(new.velocity, c) and not flags.M1 and not flags.M2
    moving, flags = apply_limits(FlightState(5.0, 0.0, 0.0), c, lim, 0.1)
    assert flags.M1 and flags.M2 and abs(moving.varpi_rad) <= 0.01 + 1e-12
