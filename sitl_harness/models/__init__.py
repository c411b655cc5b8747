"""The models shared by the offline simulator and the SITL harness, pure numpy.

- :mod:`sitl_harness.models.vehicle`: the vehicle kinematics (eq 1 / 20 with the limits
  of eq 3, an optional first-order response): :class:`VehicleState`,
  :class:`VehicleDynamics`, :func:`advance` and its batch twin :func:`advance_batch`;
- :mod:`sitl_harness.models.target`: the target's motion in the paper's discrete form
  (eq 2), :class:`TargetTrajectory`;
- :mod:`sitl_harness.models.measurement`: the target measurement model
  (``docs/spec/mission-format.md`` ``target.measurement``), :class:`MeasurementModel`.

They import nothing of ``companion`` (``tests/test_architecture.py``).
"""

from sitl_harness.models.measurement import BLOCK, Measurement, MeasurementModel, noise_block
from sitl_harness.models.target import AngleFn, TargetTrajectory
from sitl_harness.models.vehicle import VehicleDynamics, VehicleState, advance, advance_batch

__all__ = [
    "BLOCK",
    "AngleFn",
    "Measurement",
    "MeasurementModel",
    "TargetTrajectory",
    "VehicleDynamics",
    "VehicleState",
    "advance",
    "advance_batch",
    "noise_block",
]
