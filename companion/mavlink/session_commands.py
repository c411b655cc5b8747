"""The commands a :class:`~companion.mavlink.session.MavlinkSession` sends the vehicle.

:class:`CommandVerbs` holds the session's outgoing verbs (COMMAND_LONG with its retries,
mode requests, arm / disarm, take-off, land, message intervals, PARAM_SET, velocity
setpoints and STATUSTEXT; docs/spec/mavlink-notes.md "Modes" and "Offboard / guided
velocity control"). It is a base class of the session, which owns the state these
methods use (declared below), so that the session's module stays readable. Every mode
the companion asks for is told to the session's
:class:`~companion.mavlink.modes.ModeConfirmation`, so that the autopilot's
acknowledged change is taken at once.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.codec import MavlinkCodec
from companion.mavlink.commands import PendingCommand, PendingParam, PendingRequests
from companion.mavlink.datagram import EventQueue
from companion.mavlink.modes import ModeConfirmation, mode_command_params, normalized_request
from companion.mavlink.outgoing import (
    command_long_params,
    statustext_messages,
    takeoff_params,
    velocity_setpoint,
    velocity_values,
)
from companion.mavlink.protocol import (
    AUTOPILOT_COMPONENT_ID,
    COMMAND_RETRY_S,
    Addr,
    SessionError,
)

__all__ = ["CommandVerbs"]


class CommandVerbs:
    """The outgoing verbs of :class:`~companion.mavlink.session.MavlinkSession`."""

    _codec: MavlinkCodec
    _events: EventQueue
    _out: list[tuple[bytes, Addr | None]]
    _requests: PendingRequests
    _modes: ModeConfirmation
    _arming: ModeConfirmation
    _next_id: int
    _statustext_id: int
    _start_s: float
    vehicle_system: int | None
    vehicle_addr: Addr | None
    autopilot: str | None
    vehicle_type: int
    armed: bool
    last_setpoint_s: float | None

    def send_command(self, command: int, params: Sequence[float] = (), *, now_s: float,
                     target_component: int = AUTOPILOT_COMPONENT_ID) -> int:
        """Queue a COMMAND_LONG (retried 4 x 0.5 s); returns its ``command_id``.

        ``params`` are p1..p7 (missing ones are 0). A second command with the same
        MAV_CMD while the first still waits supersedes it (COMMAND_ACK does not say
        which one it answers): the first ends with ``CommandTimedOut(reason=
        "superseded")``.
        """
        target = (self._require_vehicle(), target_component)
        cmd = PendingCommand(self._new_id(), int(command), command_long_params(params),
                             target, 1, now_s + COMMAND_RETRY_S)
        superseded = self._requests.add_command(cmd)
        if superseded is not None:
            self._events.put(superseded)
        self._queue(cmd.message(confirmation=0))
        return cmd.command_id

    def set_mode(self, mode: str, *, now_s: float) -> int:
        """MAV_CMD_DO_SET_MODE for a normalized (``offboard``, ``hold``, ...) or raw name."""
        self._require_vehicle()
        params = mode_command_params(self.autopilot or "generic", mode, self.armed,
                                     self.vehicle_type)
        self._modes.request(normalized_request(self.autopilot or "generic", mode))
        return self.send_command(mavlink2.MAV_CMD_DO_SET_MODE, params, now_s=now_s)

    def arm(self, *, now_s: float) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM p1 = 1 (docs/spec/mavlink-notes.md "Modes")."""
        self._arming.request("armed")
        return self.send_command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), now_s=now_s)

    def disarm(self, *, now_s: float) -> int:
        self._arming.request("disarmed")
        return self.send_command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,), now_s=now_s)

    def takeoff(self, alt_m: float, *, now_s: float) -> int:
        """MAV_CMD_NAV_TAKEOFF (22), the last step of a take-off (docs/spec/mavlink-notes.md
        "Modes").

        PX4 reads the altitude from MIS_TAKEOFF_ALT, which the caller sets first with
        :meth:`set_param` and its PARAM_VALUE echo; p7 (AMSL) is NaN, as MAVSDK sends.
        ArduPilot takes the relative altitude in p7 (the caller switches to GUIDED and
        arms first).
        """
        if not (math.isfinite(alt_m) and alt_m > 0.0):
            raise ValueError(f"take-off altitude must be positive, got {alt_m}")
        self._require_vehicle()
        self._modes.request("takeoff")
        return self.send_command(mavlink2.MAV_CMD_NAV_TAKEOFF,
                                 takeoff_params(self.autopilot, alt_m), now_s=now_s)

    def land(self, *, now_s: float) -> int:
        """MAV_CMD_NAV_LAND (21) at the current position."""
        nan = math.nan
        self._modes.request("land")
        return self.send_command(mavlink2.MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, nan, nan, nan, nan),
                                 now_s=now_s)

    def request_message_interval(self, message_id: int, rate_hz: float, *,
                                 now_s: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL (511): ask the vehicle to stream a message."""
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f"rate must be positive, got {rate_hz}")
        return self.send_command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                                 (float(message_id), 1e6 / rate_hz), now_s=now_s)

    def set_param(self, name: str, value: float, *, now_s: float,
                  param_type: int = mavlink2.MAV_PARAM_TYPE_REAL32) -> int:
        """PARAM_SET, retried until the PARAM_VALUE echo of ``name``; returns a request id."""
        if not (0 < len(name) <= 16 and name.isascii()):
            raise ValueError(f"bad parameter name {name!r}")
        if not math.isfinite(value):
            raise ValueError(f"parameter value must be finite, got {value}")
        target = (self._require_vehicle(), AUTOPILOT_COMPONENT_ID)
        p = PendingParam(self._new_id(), name, float(value), param_type, target, 1,
                         now_s + COMMAND_RETRY_S)
        self._requests.add_param(p)
        self._queue(p.message())
        return p.request_id

    def send_velocity_ned(self, v_ned_m_s: Sequence[float] | np.ndarray,
                          yaw_rad: float | None = None, *, now_s: float) -> None:
        """SET_POSITION_TARGET_LOCAL_NED, frame 1, mask 3527 (2503 with a yaw)."""
        v = velocity_values(v_ned_m_s, yaw_rad)
        target = (self._require_vehicle(), AUTOPILOT_COMPONENT_ID)
        self._queue(velocity_setpoint(self._time_boot_ms(now_s), target, v, yaw_rad))
        self.last_setpoint_s = now_s

    def send_statustext(self, text: str, severity: int = mavlink2.MAV_SEVERITY_INFO, *,
                        now_s: float) -> None:
        """STATUSTEXT; text longer than 50 bytes goes out in MAVLink 2 chunks."""
        del now_s  # no time stamp in STATUSTEXT; kept for a uniform signature
        messages, self._statustext_id = statustext_messages(text, severity,
                                                            self._statustext_id)
        for msg in messages:
            self._queue(msg)

    # ---- internals

    def _new_id(self) -> int:
        i = self._next_id
        self._next_id += 1
        return i

    def _require_vehicle(self) -> int:
        if self.vehicle_system is None:
            raise SessionError("no vehicle heard yet: wait for its heartbeat first")
        return self.vehicle_system

    def _time_boot_ms(self, now_s: float) -> int:
        return int(max(0.0, now_s - self._start_s) * 1000.0) % (1 << 32)

    def _queue(self, msg: mavlink2.MAVLink_message) -> None:
        self._out.append((self._codec.pack(msg), self.vehicle_addr))

