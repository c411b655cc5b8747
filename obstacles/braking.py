"""How far a vehicle flies while it brakes: the guard's stop margin as a function of speed.

The guard (:mod:`obstacles.avoidance`) extends every checked step by the flight the
vehicle needs to stop after it. It used to be one time for every speed (three time
constants of the lag, or ``v_max / max_accel``), so a vehicle at half speed kept the
stop margin of full speed: in clutter the guard refused most commands and the
vehicle crept (docs/planning.md, "What the obstacles cost"). A velocity-tracking
vehicle braking from speed ``v`` to ``v_b`` (the guard's brake, ``v_min``) under the
harness's model (``dv/dt = (v_sp - v) / tau`` with ``|dv/dt| <= a``,
:mod:`sitl_harness.models.vehicle`) flies

* an acceleration-limited part while ``v - v_b > a tau'``: ``(v^2 - v1^2) / (2 a)``,
  ``v1 = v_b + a tau'``;
* the lag's tail from ``min(v - v_b, a tau')``: that difference times ``tau'``;
* and ``v_b`` itself for three time constants (the old margin, at the brake speed).

``tau' = Ts / (1 - exp(-Ts / tau))`` (>= ``tau``) is the lag as the simulator
integrates it at the sample time (the step's velocity is the exact solution, the
position the trapezoid of the step's velocities, which flies less than ``tau'``
does); it tends to ``tau`` as ``Ts`` goes to 0, so it bounds a continuous lag too.
The guard expresses the distance as flight time at ``v`` (:meth:`BrakeModel.stop_time_s`,
at least ``3 tau'`` so that it never falls with speed), so its capsules keep their
shape: ``v (Ts + stop time)``. This is a departure from
neither the paper (whose ideal vehicle stops at once: zero) nor the spec (§13 asks
for "room to stop" without a model); it is the model the harness flies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

LAG_CONSTANTS = 3.0  # time constants flown at the brake speed (95 % of a change shed)


@dataclass(frozen=True)
class BrakeModel:
    """A vehicle's braking: ``time_constant_s`` (tau, 0: none), ``max_accel_m_s2``
    (None: unbounded), ``v_brake_m_s`` (the speed it brakes to, ``v_min``) and
    ``sample_time_s`` (the step it is integrated at; 0: continuous)."""

    time_constant_s: float = 0.0
    max_accel_m_s2: float | None = None
    v_brake_m_s: float = 0.0
    sample_time_s: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.time_constant_s) and self.time_constant_s >= 0.0):
            raise ValueError(f"time_constant_s must be >= 0, not {self.time_constant_s}")
        a = self.max_accel_m_s2
        if a is not None and not (math.isfinite(a) and a > 0.0):
            raise ValueError(f"max_accel_m_s2 must be > 0, not {a}")
        if not (math.isfinite(self.v_brake_m_s) and self.v_brake_m_s >= 0.0):
            raise ValueError(f"v_brake_m_s must be >= 0, not {self.v_brake_m_s}")

    @property
    def lag_s(self) -> float:
        """``tau'``: the lag as integrated at the sample time (module notes)."""
        tau, ts = self.time_constant_s, self.sample_time_s
        if tau <= 0.0:
            return 0.0
        return tau if ts <= 0.0 else ts / -math.expm1(-ts / tau)

    def distance_m(self, speed_m_s: float) -> float:
        """Flight from ``speed_m_s`` until the brake has taken hold (module notes)."""
        v = abs(float(speed_m_s))
        lag, a, vb = self.lag_s, self.max_accel_m_s2, self.v_brake_m_s
        excess = max(v - vb, 0.0)
        d = min(v, vb) * LAG_CONSTANTS * lag
        if a is None:
            return d + excess * lag
        knee = a * lag  # the speed excess below which the lag, not ``a``, sets the rate
        if excess > knee:
            v1 = vb + knee
            d += (v * v - v1 * v1) / (2.0 * a)
        return d + min(excess, knee) * lag

    def stop_time_s(self, speed_m_s: float) -> float:
        """:meth:`distance_m` as flight time at ``speed_m_s``, and at least ``3 tau'``
        (0 for the ideal vehicle). The floor makes it non-decreasing in speed (the
        distance over the speed falls from ``3 tau'`` just above the brake speed before
        it rises), which the guard's chain of checks needs: a vehicle slowing down
        must never need more stop time than the step that let it fly faster."""
        v = abs(float(speed_m_s))
        floor = LAG_CONSTANTS * self.lag_s
        if v <= 0.0:
            return floor
        return max(floor, self.distance_m(v) / v)

    def stop_times_s(self, speed_m_s: np.ndarray) -> np.ndarray:
        """:meth:`stop_time_s` of each element, the same floats (the guard's bulk
        search must decide as its scalar path does)."""
        v = np.abs(np.asarray(speed_m_s, dtype=float))
        lag, a, vb = self.lag_s, self.max_accel_m_s2, self.v_brake_m_s
        excess = np.maximum(v - vb, 0.0)
        d = np.minimum(v, vb) * LAG_CONSTANTS * lag
        if a is None:
            d = d + excess * lag
        else:
            knee = a * lag
            v1 = vb + knee
            d = np.where(excess > knee, d + (v * v - v1 * v1) / (2.0 * a), d)
            d = d + np.minimum(excess, knee) * lag
        floor = LAG_CONSTANTS * lag
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(v > 0.0, np.maximum(floor, d / v), floor)
