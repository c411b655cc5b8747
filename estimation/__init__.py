"""Estimation: the target tracker guidance reads, and the covariances of the LOS angles.

ENU metres, z up, SI units (imports flow estimation -> guidance, never back):

- :mod:`estimation.target_estimate`: :class:`TargetEstimate` (what guidance reads) and
  the pass-through estimators for perfect measurements;
- :mod:`estimation.tracker`: :class:`TargetTracker`, the filterpy Kalman / IMM tracker,
  put together from :mod:`estimation.motion_models` (CV / CA, F and Q),
  :mod:`estimation.mode_chain` (the IMM's Markov matrix), :mod:`estimation.gating`
  (innovation gate, manoeuvre chain, fading), :mod:`estimation.imm_filters` (the
  filterpy steps), :mod:`estimation.measurement_input` and
  :mod:`estimation.tracker_types`;
- :mod:`estimation.batch_tracker`: :class:`BatchIMMTracker`, ``n`` IMM trackers in
  lockstep for campaigns (kernels in :mod:`estimation.batch_kernels`);
- :mod:`estimation.los_covariance`, :mod:`estimation.pose_covariance`: the paper's
  covariance of the LOS angles and of the pose increments
  (docs/spec/guidance-math.md).
"""

from estimation.batch_tracker import BatchIMMTracker
from estimation.flight_angles import velocity_angles
from estimation.los_covariance import (
    joint_covariance,
    los_angles_with_covariance,
    los_covariance,
    los_covariance_from_parts,
)
from estimation.target_estimate import (
    PerfectMeasurementBatch,
    PerfectMeasurementEstimator,
    TargetEstimate,
    predict,
)
from estimation.tracker import TargetTracker, TrackerOptions, UpdateOutcome

__all__ = [
    "BatchIMMTracker",
    "PerfectMeasurementBatch",
    "PerfectMeasurementEstimator",
    "TargetEstimate",
    "TargetTracker",
    "TrackerOptions",
    "UpdateOutcome",
    "joint_covariance",
    "los_angles_with_covariance",
    "los_covariance",
    "los_covariance_from_parts",
    "predict",
    "velocity_angles",
]
