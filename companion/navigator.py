"""A vehicle's navigator: the stateful wrapper the simulators and the daemon hold.

It owns what must persist between steps (the target estimator and the limiter's turn
memory) and calls the pure :func:`companion.nav_step.nav_step`. The offline simulator
and the asyncio daemon both drive a :class:`Navigator`; only where the vehicle state
and the target measurements come from differs.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from companion.nav_step import NavParams, NavStep, nav_step
from estimation.target_estimate import PerfectMeasurementEstimator, TargetEstimate
from guidance.limits import FlightState


@dataclass
class Navigator:
    params: NavParams
    estimator: PerfectMeasurementEstimator = field(default_factory=PerfectMeasurementEstimator)
    last_step: NavStep | None = None
    last_estimate: TargetEstimate | None = None
    _flight: FlightState | None = None

    def measure(self, t_s: float, p_enu_m: np.ndarray, v_enu_m_s: np.ndarray) -> TargetEstimate:
        """Feed one target measurement (engagement time ``t_s``)."""
        self.last_estimate = self.estimator.update(t_s, p_enu_m, v_enu_m_s)
        return self.last_estimate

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
             estimate: TargetEstimate) -> NavStep:
        s = nav_step(k, t_s, p_enu_m, flight, estimate, self.params)
        self.last_step = s
        self._flight = s.flight
        return s
