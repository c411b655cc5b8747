"""Commands to the simulated autopilot (``docs/spec/mavlink-notes.md`` "Modes",
"Telemetry a client expects"): COMMAND_LONG, COMMAND_INT and SET_MODE, each answered
by one COMMAND_ACK, and the small requests answered at once (TIMESYNC, PING).

Commands: DO_SET_MODE (176) and SET_MODE (acknowledged with ``command = 11`` as
ArduPilot does), COMPONENT_ARM_DISARM (400, with the force magic), NAV_TAKEOFF,
NAV_LAND, NAV_RETURN_TO_LAUNCH, SET_MESSAGE_INTERVAL (511), REQUEST_MESSAGE (512),
GET_MESSAGE_INTERVAL (510), GET_HOME_POSITION (410), REQUEST_AUTOPILOT_CAPABILITIES
(520). A client retry (same sender, command and parameters within ``retry_window_s``
of an accepted command, with no arm or mode change since) is acknowledged again with
the same result and not acted on twice; a retry of a rejected command is evaluated
again (it never acted, so it cannot act twice).
"""

from __future__ import annotations

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

from sitl_harness.autopilot.dialect import (
    ACCEPTED,
    DEFAULT_INTERVALS,
    DENIED,
    FORCE_DISARM_MAGIC,
    UNSUPPORTED,
    finite,
    iround,
    param_key,
    px4_mode_name,
)
from sitl_harness.autopilot.modes import ModeMixin
from sitl_harness.autopilot.state import RecentCommand

# the commands that only read: a retry is answered again, with the data
READ_COMMANDS = (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_GET_HOME_POSITION,
                 mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                 mavlink.MAV_CMD_GET_MESSAGE_INTERVAL)


class CommandMixin(ModeMixin):
    """Decodes, de-duplicates, executes and acknowledges commands."""

    def _on_command_long(self, msg: Message, now_s: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7)
        self._command(msg, msg.command, params, now_s, frame=None)

    def _on_command_int(self, msg: Message, now_s: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y),
                  msg.z)
        self._command(msg, msg.command, params, now_s, frame=msg.frame)

    def _on_set_mode(self, msg: Message, now_s: float) -> None:
        if not self._for_us(msg.target_system, None):
            return
        params = (float(msg.base_mode), float(msg.custom_mode))
        self._command(msg, mavlink.MAVLINK_MSG_ID_SET_MODE, params, now_s, frame=None)

    def _command(self, msg: Message, command: int, params: tuple[float, ...], now_s: float,
                 frame: int | None) -> None:
        self._counters["commands_received"] += 1
        self._cmd_ids[str(command)] += 1
        self._now = now_s
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        key = (*src, command)
        norm = tuple(param_key(float(p)) for p in params)
        rec = self._recent.get(key)
        if (rec is not None and rec.params == norm and now_s - rec.t_s <= self.config.retry_window_s
                and rec.version == self._version):
            self._counters["commands_deduplicated"] += 1
            self._ack(command, rec.result, src)
            if command in READ_COMMANDS:
                self._reply_request(command, params)  # a read: answer the retry again
            return
        mark = len(self._outbox)
        result = self._execute(command, params, frame)
        self._ack(command, result, src, at=mark)  # the ack first, then e.g. a heartbeat
        if result == ACCEPTED:
            self._reply_request(command, params)
            self._recent[key] = RecentCommand(norm, now_s, result, self._version)
        if len(self._recent) > 256:
            self._recent = {k: r for k, r in self._recent.items()
                            if now_s - r.t_s <= self.config.retry_window_s}

    def _execute(self, command: int, p: tuple[float, ...], frame: int | None) -> int:
        if command == mavlink.MAVLINK_MSG_ID_SET_MODE:
            base, custom = int(p[0]), int(p[1])
            if not base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return UNSUPPORTED
            return self._request_mode(self._decode_custom(custom), self._now)
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            if not finite(*p[:3]) or not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return UNSUPPORTED
            if self._px4:
                name = px4_mode_name(int(p[1]), int(p[2]))
            else:
                name = mavutil.mode_mapping_acm.get(int(p[1]))
            return self._request_mode(name, self._now)
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm_disarm(p[0], p[1])
        if command == mavlink.MAV_CMD_NAV_TAKEOFF:
            relative = frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                 mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
            return self._start_takeoff(p[6], relative=relative or not self._px4)
        if command == mavlink.MAV_CMD_NAV_LAND:
            if not self._armed:
                return ACCEPTED if self._on_ground() else DENIED
            self._set_mode("LAND")
            return ACCEPTED
        if command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            if not self._armed:
                return DENIED
            self._set_mode("RTL")
            return ACCEPTED
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(p[0], p[1])
        if command in (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL):
            ok = finite(p[0]) and int(p[0]) in self._intervals
            return ACCEPTED if ok else UNSUPPORTED
        if command in (mavlink.MAV_CMD_GET_HOME_POSITION,
                       mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            return ACCEPTED
        return UNSUPPORTED

    def _decode_custom(self, custom: int) -> str | None:
        if self._px4:
            return px4_mode_name((custom >> 16) & 0xFF, (custom >> 24) & 0xFF)
        return mavutil.mode_mapping_acm.get(custom)

    def _arm_disarm(self, p1: float, p2: float) -> int:
        force = p2 == FORCE_DISARM_MAGIC
        if p1 == 1.0:
            if self._armed:
                return ACCEPTED
            if not self._on_ground() and not force:
                return DENIED
            self._set_armed(True)
            return ACCEPTED
        if p1 == 0.0:
            if not self._armed:
                return ACCEPTED
            if not self._on_ground() and not force:
                self._statustext(mavlink.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
                return DENIED
            self._set_armed(False)
            return ACCEPTED
        return DENIED

    def _set_interval(self, msg_id: float, interval_us: float) -> int:
        if not finite(msg_id, interval_us) or int(msg_id) not in self._intervals:
            return UNSUPPORTED
        mid = int(msg_id)
        if interval_us == -1:
            self._intervals[mid] = None
        elif interval_us == 0:
            self._intervals[mid] = DEFAULT_INTERVALS[mid]
        elif interval_us > 0:
            self._intervals[mid] = interval_us / 1e6
        else:
            return DENIED
        if self._t is not None:
            self._due[mid] = self._t
        return ACCEPTED

    def _reply_request(self, command: int, p: tuple[float, ...]) -> None:
        if command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            self._queue(self._BUILDERS[int(p[0])](self))
        elif command == mavlink.MAV_CMD_GET_HOME_POSITION:
            self._queue(self._home_position())
        elif command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._queue(self._autopilot_version())
        elif command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            iv = self._intervals.get(int(p[0]))
            self._queue(mavlink.MAVLink_message_interval_message(
                int(p[0]), -1 if iv is None else iround(iv * 1e6)))

    def _ack(self, command: int, result: int, src: tuple[int, int], at: int | None = None) -> None:
        self._counters["commands_acked"] += 1
        self._counters[f"acks_result_{result}"] += 1
        self._queue(mavlink.MAVLink_command_ack_message(
            command, result, 0, 0, src[0], src[1]))
        if at is not None:
            self._outbox.insert(at, self._outbox.pop())

    # ================================================================ small requests
    def _on_timesync(self, msg: Message, now_s: float) -> None:
        if msg.tc1 == 0:
            self._queue(mavlink.MAVLink_timesync_message(self._time_ns(now_s), msg.ts1))

    def _on_ping(self, msg: Message, now_s: float) -> None:
        """A ping request (target 0/0) is answered with the same seq and time (MAVSDK
        pings a PX4 vehicle to measure latency)."""
        if msg.target_system == 0 and msg.target_component == 0:
            self._queue(mavlink.MAVLink_ping_message(
                msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))

    def _on_heartbeat(self, msg: Message, now_s: float) -> None:
        self._counters["client_heartbeats"] += 1

