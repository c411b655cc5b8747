"""Guidance: the paper's 3-D parallel navigation, its baselines and the flight limits.

ENU metres, z up, SI units; guidance imports no other project package:

- :mod:`guidance.frames`, :mod:`guidance.geodesy`: directions, LOS angles, ENU/NED and
  the geodetic origin (docs/spec/guidance-math.md §1);
- :mod:`guidance.law`: the :class:`GuidanceLaw` protocol, :class:`Engagement` and
  :class:`LawCommand`;
- :mod:`guidance.parallel`: :class:`ParallelNavigation` (the vector law and Table 1,
  LOS shaping); :mod:`guidance.baselines`: pure pursuit, PPN and APN;
- :mod:`guidance.limits`: the rate limits of eq (3) (:func:`apply_limits`);
- :mod:`guidance.intercept`, :mod:`guidance.oracle`: the step-approach intercept test
  and the oracle interception time;
- :mod:`guidance.arrival`: synchronous arrival of several vehicles.
"""

from guidance.arrival import ArrivalPlan, SynchronousPlanner, plan_synchronous
from guidance.baselines import APN, PPN, PurePursuit
from guidance.frames import angles, direction, enu_to_ned, los_angles, ned_to_enu, wrap_pi
from guidance.geodesy import GeodeticOrigin
from guidance.intercept import StepApproach, step_approach
from guidance.law import Engagement, GuidanceLaw, LawCommand
from guidance.limits import (
    FlightBatch,
    FlightState,
    LimitFlags,
    RateLimits,
    apply_limits,
    apply_limits_batch,
)
from guidance.oracle import oracle_time_continuous, oracle_time_piecewise
from guidance.parallel import ParallelNavigation, parallel_velocity, table1_velocity

__all__ = [
    "APN",
    "PPN",
    "ArrivalPlan",
    "Engagement",
    "FlightBatch",
    "FlightState",
    "GeodeticOrigin",
    "GuidanceLaw",
    "LawCommand",
    "LimitFlags",
    "ParallelNavigation",
    "PurePursuit",
    "RateLimits",
    "StepApproach",
    "SynchronousPlanner",
    "angles",
    "apply_limits",
    "apply_limits_batch",
    "direction",
    "enu_to_ned",
    "los_angles",
    "ned_to_enu",
    "oracle_time_continuous",
    "oracle_time_piecewise",
    "parallel_velocity",
    "plan_synchronous",
    "step_approach",
    "table1_velocity",
    "wrap_pi",
]
