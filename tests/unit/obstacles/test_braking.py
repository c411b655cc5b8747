"""The guard's braking model (obstacles/braking.py) against the vehicle model it stands
for (sitl_harness/models/vehicle.py): from every speed, for a lag, an acceleration
bound and both, the distance flown until the brake has taken hold is within the
model's, and not far within it (the model is what lets a vehicle fly fast in clutter)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from guidance.limits import FlightState, RateLimits
from obstacles.braking import BrakeModel
from sitl_harness.models.vehicle import VehicleDynamics, VehicleState, advance

V_BRAKE = 0.5
DYNAMICS = [(0.3, 8.0), (0.3, None), (0.0, 5.0), (0.6, 3.0), (0.1, 20.0), (0.05, None)]


def _flown_until_braked(v0: float, tau: float, accel: float | None, Ts: float) -> float:
    """Distance the simulator flies from ``v0`` (level, along x) on the brake command
    (``v_min`` ahead) until the speed excess over ``v_min`` is down to 5 %."""
    limits = RateLimits(V_BRAKE, 30.0, 1.0, 1.0)
    dyn = VehicleDynamics(limits, tau, accel)
    state = VehicleState(np.zeros(3), np.array([v0, 0.0, 0.0]), FlightState(v0, 0.0, 0.0))
    brake = np.array([V_BRAKE, 0.0, 0.0])
    for _ in range(10_000):
        if float(np.linalg.norm(state.v_m_s)) - V_BRAKE <= 0.05 * (v0 - V_BRAKE):
            return float(state.p_m[0])
        state = advance(state, brake, Ts, dyn)
    raise AssertionError("the brake never took hold")


@pytest.mark.parametrize(("tau", "accel"), DYNAMICS)
@pytest.mark.parametrize("Ts", [0.05, 0.1, 0.02])
def test_the_simulator_brakes_within_the_model(tau, accel, Ts):
    model = BrakeModel(tau, accel, V_BRAKE, Ts)
    for v0 in (1.0, 2.0, 5.0, 8.0, 13.8, 20.0, 28.0):
        flown = _flown_until_braked(v0, tau, accel, Ts)
        d = model.distance_m(v0)
        assert flown <= d * (1.0 + 1e-6), (v0, flown, d)  # the cap's last step rounds
        if v0 >= 10.0 * V_BRAKE:
            assert flown >= 0.5 * d, (v0, flown, d)  # a bound, not a blanket


def test_the_old_constant_stop_time_was_twice_the_flight_at_speed():
    """What the model replaced: ``max(3 tau, v_max / a)`` of flight at every speed (the
    random fields' airframe: 0.3 s, 8 m/s^2, v_max 13.8 m/s). At full speed the model
    asks for about half of it, and at half speed no more (the floor, 3 tau')."""
    model = BrakeModel(0.3, 8.0, V_BRAKE, 0.05)
    old = max(3 * 0.3, 13.8 / 8.0)
    assert 0.45 < model.stop_time_s(13.8) / old < 0.6
    assert model.stop_time_s(6.9) / old < 0.6


def test_the_ideal_vehicle_stops_at_once_and_a_slow_one_keeps_three_lags():
    assert BrakeModel().stop_time_s(20.0) == 0.0
    assert BrakeModel().distance_m(20.0) == 0.0
    lag = BrakeModel(0.3, None, V_BRAKE, 0.05)
    assert lag.stop_time_s(0.0) == pytest.approx(3 * lag.lag_s)
    assert lag.stop_time_s(0.2) == pytest.approx(3 * lag.lag_s)
    assert lag.lag_s > 0.3 and BrakeModel(0.3).lag_s == 0.3  # integrated vs continuous


@pytest.mark.parametrize(("tau", "accel"), DYNAMICS)
def test_the_distance_and_the_stop_time_rise_with_speed(tau, accel):
    """The stop time never falls with speed: a vehicle that slows down needs no more
    stop time than the step before allowed for (the guard's checks chain)."""
    model = BrakeModel(tau, accel, V_BRAKE, 0.05)
    speeds = np.linspace(0.0, 30.0, 241)
    d = [model.distance_m(v) for v in speeds[speeds >= V_BRAKE]]
    assert all(b > a for a, b in itertools.pairwise(d))
    assert model.distance_m(0.0) == 0.0
    t = [model.stop_time_s(v) for v in speeds]
    assert all(b >= a - 1e-12 for a, b in itertools.pairwise(t))  # (to rounding)


@pytest.mark.parametrize(("tau", "accel"), DYNAMICS)
def test_the_bulk_stop_times_are_the_scalar_ones_bit_for_bit(tau, accel):
    model = BrakeModel(tau, accel, V_BRAKE, 0.05)
    speeds = np.concatenate([[0.0, 0.25, V_BRAKE, 2.0],
                             np.random.default_rng(1).uniform(0.0, 40.0, 200)])
    bulk = model.stop_times_s(speeds)
    assert bulk.tolist() == [model.stop_time_s(v) for v in speeds.tolist()]


@pytest.mark.parametrize("bad", [{"time_constant_s": -0.1}, {"max_accel_m_s2": 0.0},
                                 {"max_accel_m_s2": math.inf}, {"v_brake_m_s": -1.0},
                                 {"time_constant_s": math.nan}])
def test_bad_parameters_are_refused(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        BrakeModel(**bad)
