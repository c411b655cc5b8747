"""Identities, periods and protocol constants the sans-I/O sessions share.

From docs/spec/mavlink-notes.md: our identity ("Identities and ports": system 245,
component 191 = MAV_COMP_ID_ONBOARD_COMPUTER), the 1 Hz heartbeat and its 3 s timeout
("Heartbeat"), the COMMAND_LONG retry rule and the velocity-setpoint type masks
("Modes", "Offboard / guided velocity control"). Also the one exception type of a
caller's mistake (docs/spec/style-anchors.md §1); a peer's fault never raises.
"""

from __future__ import annotations

from collections.abc import Hashable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

__all__ = [
    "AUTOPILOT_COMPONENT_ID",
    "AUTOPILOT_NAMES",
    "COMMAND_RETRY_S",
    "COMMAND_TRIES",
    "COMPANION_COMPONENT_ID",
    "DEFAULT_SYSTEM_ID",
    "FRAME_LOCAL_NED",
    "HEARTBEAT_PERIOD_S",
    "HEARTBEAT_TIMEOUT_S",
    "IN_PROGRESS_WAIT_S",
    "LANDED_STATES",
    "RESULT_NAMES",
    "TYPE_MASK_VELOCITY",
    "TYPE_MASK_VELOCITY_YAW",
    "Addr",
    "SessionError",
    "heartbeat_message",
    "next_heartbeat_s",
]

Addr = Hashable  # whatever the shell passes as a peer address, e.g. ("127.0.0.1", 14540)

DEFAULT_SYSTEM_ID = 245
COMPANION_COMPONENT_ID = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
AUTOPILOT_COMPONENT_ID = 1  # MAV_COMP_ID_AUTOPILOT1

HEARTBEAT_PERIOD_S = 1.0
HEARTBEAT_TIMEOUT_S = 3.0
COMMAND_TRIES = 4
COMMAND_RETRY_S = 0.5
IN_PROGRESS_WAIT_S = 3.0  # after MAV_RESULT_IN_PROGRESS: no more retries, wait this long

FRAME_LOCAL_NED = mavlink2.MAV_FRAME_LOCAL_NED  # 1
TYPE_MASK_VELOCITY = 3527  # 0x0DC7: ignore position, acceleration, yaw, yaw rate
TYPE_MASK_VELOCITY_YAW = 2503  # 0x09C7: velocity plus absolute yaw (what MAVSDK sends)

AUTOPILOT_NAMES = {mavlink2.MAV_AUTOPILOT_PX4: "px4", mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA:
                   "ardupilot"}
LANDED_STATES = {0: "undefined", 1: "on_ground", 2: "in_air", 3: "takeoff", 4: "landing"}
RESULT_NAMES = {k: v.name.removeprefix("MAV_RESULT_")
                for k, v in mavlink2.enums["MAV_RESULT"].items()}


class SessionError(RuntimeError):
    """A caller's mistake that is not a bad value (those raise ValueError)."""


def heartbeat_message() -> mavlink2.MAVLink_heartbeat_message:
    """Our HEARTBEAT: MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, MAV_STATE_ACTIVE
    (docs/spec/mavlink-notes.md "Identities and ports")."""
    return mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
        mavlink2.MAV_STATE_ACTIVE, 3)


def next_heartbeat_s(scheduled_s: float, now_s: float) -> float:
    """When the heartbeat after the one due at ``scheduled_s`` (sent at ``now_s``) is due:
    on the 1 Hz grid, skipping the beats missed while the session was not called."""
    return max(scheduled_s + HEARTBEAT_PERIOD_S, now_s + 0.5 * HEARTBEAT_PERIOD_S)
