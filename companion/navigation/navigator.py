"""A vehicle's navigator: the stateful wrapper the simulators and the daemon hold.

It owns what must persist between steps (the target estimator and the limiter's turn
memory) and calls the pure :func:`companion.navigation.step.nav_step`. The offline simulator
and the asyncio daemon both drive a :class:`Navigator`; only where the vehicle state
and the target measurements come from differs.

The estimator is the filterpy :class:`~estimation.tracker.TargetTracker` (IMM over
constant-velocity and constant-acceleration models) whenever measurements are real:
noisy, sparse or arriving over MAVLink. Only the offline simulator with the mission's
default *perfect* measurement (exact position and held velocity every step) uses
:class:`~estimation.target_estimate.PerfectMeasurementEstimator`, because there is
nothing to filter and a filter would only add lag to the paper's discrete model.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from companion.navigation.path_mode import NavMode
from companion.navigation.step import NavParams, NavStep, nav_step
from estimation.target_estimate import PerfectMeasurementEstimator, TargetEstimate, predict
from estimation.tracker import TargetTracker
from guidance.limits import FlightState
from obstacles.planner import Plan

ESTIMATORS = ("auto", "raw", "cv", "ca", "imm")
SHORT_HORIZON_S = 0.25  # up to this far past a measurement the step extrapolates cheaply


def make_estimator(measurement, exact: bool, kind: str = "auto",
                   ) -> PerfectMeasurementEstimator | TargetTracker:
    """The estimator for a mission ``MeasurementSpec``; ``exact`` = truth is fed as is.

    ``kind``: ``auto`` (the tracker's IMM, or pass-through for exact perfect data),
    ``raw`` (the latest measurement extrapolated, for comparisons: what guidance must
    not be fed, docs/spec/guidance-math.md §12), or a tracker model ``cv`` / ``ca`` / ``imm``.
    """
    if kind not in ESTIMATORS:
        raise ValueError(f"estimator must be one of {ESTIMATORS}, not {kind!r}")
    if kind == "raw" or (kind == "auto" and exact and measurement.is_perfect):
        return PerfectMeasurementEstimator()
    return TargetTracker.from_measurement_spec(
        measurement, model="imm" if kind == "auto" else kind)


@dataclass
class Navigator:
    params: NavParams
    estimator: PerfectMeasurementEstimator | TargetTracker = field(
        default_factory=PerfectMeasurementEstimator)
    last_step: NavStep | None = None
    last_estimate: TargetEstimate | None = None
    gated: int = 0  # measurements the tracker refused (chi-square gate or invalid)
    _flight: FlightState | None = None

    def measure(self, t_s: float, p_enu_m: np.ndarray, v_enu_m_s: np.ndarray | None,
                position_var_m2: np.ndarray | None = None) -> bool:
        """Feed one target measurement (engagement time ``t_s``); False if refused."""
        if isinstance(self.estimator, TargetTracker):
            if position_var_m2 is not None and not np.all(np.asarray(position_var_m2) > 0):
                position_var_m2 = None  # an exact sensor: the tracker's floor applies
            out = self.estimator.update(t_s, p_enu_m, v_enu_m_s, R_p=position_var_m2)
            if not out.accepted:
                self.gated += 1
                return False
            self.last_estimate = self.estimator.estimate()
            return True
        v = np.zeros(3) if v_enu_m_s is None else v_enu_m_s
        self.last_estimate = self.estimator.update(t_s, p_enu_m, v)
        return True

    def estimate_at(self, t_s: float, cheap: bool = False) -> TargetEstimate | None:
        """The target estimate predicted to ``t_s`` (None before any measurement).

        ``cheap`` (the daemon's hot path): within ``SHORT_HORIZON_S`` of the last
        measurement, extrapolate the posterior with constant acceleration and hold its
        covariance instead of running the IMM's prediction (which costs most of a
        millisecond). The offline simulator uses the filter's full prediction."""
        if self.last_estimate is None:
            return None
        if isinstance(self.estimator, TargetTracker):
            dt = t_s - self.last_estimate.t_s
            if cheap and 0.0 <= dt <= SHORT_HORIZON_S:
                # between measurements: extrapolate the posterior (microseconds, not
                # the IMM's mixing and two filter predictions); covariance held
                return predict(self.last_estimate, t_s)
            filter_t_s = self.estimator.t_s
            assert filter_t_s is not None  # it has accepted a measurement
            return self.estimator.estimate(max(t_s, filter_t_s))
        return predict(self.last_estimate, t_s)

    @property
    def commanded_flight(self) -> FlightState | None:
        """The flight state of the last setpoint: the rate limiter's reference."""
        return self._flight

    def resync(self) -> None:
        """Forget the commanded state; the next step starts from measured velocity."""
        self._flight = None

    def flight_from_velocity(self, v_enu_m_s: np.ndarray) -> FlightState:
        """Polar flight state of a measured velocity, keeping the turn memory."""
        prev = self._flight
        if prev is None:
            return FlightState.from_velocity(v_enu_m_s)
        flown = FlightState.from_velocity(v_enu_m_s, prev.mu_rad, prev.varpi_rad)
        return replace(flown, turn_sign=prev.turn_sign)

    def step(self, k: int, t_s: float, p_enu_m: np.ndarray, flight: FlightState,
             estimate: TargetEstimate, v_flown: np.ndarray | None = None,
             speed_m_s: float | None = None, extra_stop_s: float = 0.0,
             plan: Plan | None = None) -> NavStep:
        """One :func:`~companion.navigation.step.nav_step` from this navigator's state;
        its setpoint's flight state becomes the limiter's next reference and its mode
        the next step's ``prev_mode``. ``extra_stop_s``: the guard's stop time added by
        the link this step; ``plan``: the latest global plan (None: none)."""
        prev_mode = NavMode.PARALLEL if self.last_step is None else self.last_step.nav_mode
        s = nav_step(k, t_s, p_enu_m, flight, estimate, self.params, v_flown, speed_m_s,
                     extra_stop_s, plan, prev_mode)
        self.last_step = s
        self._flight = s.flight
        return s
