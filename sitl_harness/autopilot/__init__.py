"""A sans-I/O simulated autopilot (PX4 or ArduPilot Copter flavour) for the SITL harness.

No sockets and no clock, like aioquic's ``QuicConnection`` (docs/spec/style-anchors.md §1): decoded
pymavlink messages enter through :meth:`SimulatedAutopilot.receive` with the time they
arrived, :meth:`SimulatedAutopilot.tick` advances the vehicle model to a given time in
fixed physics steps and returns the pymavlink messages to send. The asyncio shell in
``sitl_harness.server`` packs them, applies link faults and owns the sockets.

What it does follows ``docs/spec/mavlink-notes.md`` ("notes" below):

- identity and heartbeat (notes "Identities", "Heartbeat"): system 1, component 1,
  type 2 (quadrotor), autopilot 12 (PX4) or 3 (ArduPilot); ``base_mode`` carries
  CUSTOM_MODE_ENABLED and SAFETY_ARMED while armed; 1 Hz plus one at once after every
  arm or mode change.
- modes (notes "Modes"), encoded with pymavlink's tables (``mavutil.px4_map``,
  ``mavutil.mode_mapping_acm``): PX4 OFFBOARD, LOITER (AUTO.LOITER, hold), TAKEOFF,
  LAND, RTL; ArduPilot GUIDED, LOITER, RTL, LAND, BRAKE. Other known modes are DENIED
  (not simulated), unknown ones UNSUPPORTED. MAV_CMD_DO_SET_MODE (176) and the SET_MODE
  message (acknowledged with ``command = 11`` as ArduPilot does).
- commands: COMMAND_LONG and COMMAND_INT, each answered by one COMMAND_ACK. A client
  retry (same sender, command and parameters within ``retry_window_s`` of an accepted
  command, with no arm or mode change since) is acknowledged again with the same result
  and not acted on twice. A retry of a rejected command is evaluated again: it never
  acted, so it cannot act twice.
- offboard rules (notes "Offboard / guided velocity control"): PX4 refuses OFFBOARD
  (TEMPORARILY_REJECTED) unless setpoints have streamed at more than 2 Hz for about the
  last second, and leaves it for hold after ``COM_OF_LOSS_T`` without setpoints, with a
  STATUSTEXT; ArduPilot GUIDED stops the vehicle (and stays GUIDED) after
  ``GUID_TIMEOUT`` without a new velocity command, and ignores setpoints outside GUIDED.
- telemetry (notes "Telemetry a client expects"): LOCAL_POSITION_NED (50 Hz),
  GLOBAL_POSITION_INT, ATTITUDE, ATTITUDE_QUATERNION, HOME_POSITION, GPS_GLOBAL_ORIGIN,
  EXTENDED_SYS_STATE, SYS_STATUS (with the pre-arm bit 1<<28), VFR_HUD, GPS_RAW_INT,
  ALTITUDE; AUTOPILOT_VERSION on request. SET_MESSAGE_INTERVAL (511), REQUEST_MESSAGE
  (512), GET_MESSAGE_INTERVAL (510), GET_HOME_POSITION (410) and
  REQUEST_AUTOPILOT_CAPABILITIES (520) are honoured. Parameters: PARAM_REQUEST_LIST /
  READ and PARAM_SET with the PARAM_VALUE echo; the parameters are live (take-off
  altitude, climb and landing speeds, offboard / guided timeouts, disarm delay).

The vehicle flies through :func:`sitl_harness.models.vehicle.advance`: a first-order
velocity response (``time_constant_s``) with an acceleration bound, and in OFFBOARD /
GUIDED the mission's limits (speed bounds, M1, M2) exactly as the offline simulator
applies them to the companion's setpoints. The autopilot's own modes (hold, take-off,
land, RTL) may stop the vehicle: they use ``v_min = 0`` and no angle-rate bounds, as a
multicopter's position controller does. Internal state is ENU (z up); MAVLink is NED,
converted only with :mod:`guidance.frames`.

Contact with obstacles is not checked here but through ``on_step``: a callable
``on_step(t_s, previous_state, new_state)`` called after every physics step, so a
swept-volume checker (:mod:`sitl_harness.contact`) sees every segment the vehicle
flies; :meth:`SimulatedAutopilot.announce` lets it report a contact as STATUSTEXT.
``on_setpoint(t_s, state, v_enu, p_enu)`` sees every accepted offboard setpoint with
the true state it arrived in, so the same checker can judge where each setpoint leads.

The package, by concern (each a mixin over the shared :class:`AutopilotState`):
``config`` (:class:`AutopilotConfig`), ``dialect`` (MAV_RESULT names, mode tables,
parameters, stream rates), ``state`` (the state and its read-only view), ``telemetry``
(message builders, streams), ``modes`` (mode switching, arming, landed state),
``physics`` (the vehicle step), ``commands`` (COMMAND_LONG / INT, SET_MODE, acks and
retries), ``setpoints`` (SET_POSITION_TARGET_LOCAL_NED), ``parameters`` (PARAM_*) and
``simulated`` (:class:`SimulatedAutopilot`: ``receive`` and ``tick``).
"""

from sitl_harness.autopilot.config import AutopilotConfig
from sitl_harness.autopilot.dialect import (
    ACCEPTED,
    DENIED,
    FORCE_DISARM_MAGIC,
    GRAVITY_M_S2,
    HOLD,
    HOLD_MODE,
    LAND,
    LANDED_STATE_NAMES,
    OFFBOARD,
    OFFBOARD_MODE,
    RTL,
    TAKEOFF,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    Param,
    px4_custom_mode,
    px4_mode_name,
)
from sitl_harness.autopilot.simulated import SimulatedAutopilot
from sitl_harness.autopilot.state import AutopilotState, Message, SetpointHook, StepHook

__all__ = [
    "ACCEPTED",
    "DENIED",
    "FORCE_DISARM_MAGIC",
    "GRAVITY_M_S2",
    "HOLD",
    "HOLD_MODE",
    "LAND",
    "LANDED_STATE_NAMES",
    "OFFBOARD",
    "OFFBOARD_MODE",
    "RTL",
    "TAKEOFF",
    "TEMPORARILY_REJECTED",
    "UNSUPPORTED",
    "AutopilotConfig",
    "AutopilotState",
    "Message",
    "Param",
    "SetpointHook",
    "SimulatedAutopilot",
    "StepHook",
    "px4_custom_mode",
    "px4_mode_name",
]
