"""Sans-I/O MAVLink 2 session with one autopilot (docs/spec/style-anchors.md §1).

:class:`MavlinkSession` never touches a socket or a clock, like aioquic's
``QuicConnection``: bytes enter with :meth:`~MavlinkSession.receive_datagram`, leave
with :meth:`~MavlinkSession.datagrams_to_send`, :meth:`~MavlinkSession.get_timer` says
when to wake it up and :meth:`~MavlinkSession.next_event` yields the frozen events of
:mod:`companion.mavlink.events`. Every time is the caller's monotonic ``now_s``.

It follows ``docs/spec/mavlink-notes.md``:

* Identity ("Identities and ports"): our system id (default 245), component 191
  (MAV_COMP_ID_ONBOARD_COMPUTER), heartbeat type MAV_TYPE_ONBOARD_CONTROLLER, autopilot
  MAV_AUTOPILOT_INVALID, at 1 Hz.
* The vehicle is the first heartbeat from component 1 of a non-zero system; its
  ``autopilot`` field picks the dialect (12 PX4, 3 ArduPilot). It is lost after 3 s
  without a heartbeat ("Heartbeat").
* Modes ("Modes"): :mod:`companion.mavlink.modes` decodes a heartbeat's mode and
  normalizes it (``offboard``, ``hold``, ``takeoff``, ``land``, ``rtl``, else the raw
  name; ``unknown`` without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED); changes go out as
  MAV_CMD_DO_SET_MODE. Mode changes are confirmed
  (:class:`~companion.mavlink.modes.ModeConfirmation`): a mode the companion requested
  and the autopilot acknowledged is taken at the first heartbeat showing it; any other
  mode only when a later heartbeat of the vehicle (same system and component) shows it
  too, after the autopilot answered the MAV_CMD_REQUEST_MESSAGE (HEARTBEAT) the session
  sends at once, or at least 0.5 s later; so one spoofed heartbeat never changes
  ``status.mode``. The armed flag follows the same rule (arm / disarm requested and
  acknowledged: at once). Replies go to the address of the vehicle's heartbeats; an
  impostor's address takes over only after 3 s without one from it.
* Own telemetry gets the target's scrutiny: only the vehicle's system and component
  (1); LOCAL_POSITION_NED in ``time_boot_ms`` order where 0 is no free pass and a stamp
  may not lead the arrival clock by more than 2 s
  (:class:`~companion.mavlink.stamp_order.StampOrder`; a reboot is adopted after five
  consistent samples); a position jump beyond 60 m/s x elapsed + 25 m is refused and
  counted in ``rejected.invalid_values`` and ``implausible``
  (:mod:`companion.mavlink.plausibility`).
* Commands ("Modes", :mod:`companion.mavlink.commands`): COMMAND_LONG, 4 tries 0.5 s
  apart, resolved by COMMAND_ACK. There are no futures here: ``send_command`` returns
  a ``command_id`` and a :class:`~companion.mavlink.events.CommandAcked` or
  :class:`~companion.mavlink.events.CommandTimedOut` event closes it. PARAM_SET is
  retried the same way until the PARAM_VALUE echo (PX4 take-off sets MIS_TAKEOFF_ALT).
* Setpoints ("Offboard / guided velocity control"): SET_POSITION_TARGET_LOCAL_NED,
  frame MAV_FRAME_LOCAL_NED (1), type_mask 3527 (velocity only) or 2503 (velocity and
  absolute yaw in radians).
* Telemetry: LOCAL_POSITION_NED stays NED at this boundary (``guidance.frames`` is the
  only place frames meet); EXTENDED_SYS_STATE gives the landed state.
* Round trip and loss: TIMESYNC, :mod:`companion.mavlink.timesync`.

This module keeps the session's state and its message handlers; decoding and
rejecting (:mod:`companion.mavlink.datagram`), sanity gates
(:mod:`companion.mavlink.validation`, :mod:`companion.mavlink.stamp_order`) and
message building (:mod:`companion.mavlink.outgoing`) and the outgoing verbs
(:mod:`companion.mavlink.session_commands`) have their own modules.

Two kinds of error (docs/spec/style-anchors.md §1): a peer's fault (bad CRC, truncation, unknown
message, NaN, a message from another system) becomes a ``MessageRejected`` event plus a
counter and never raises; a caller's mistake (a NaN setpoint, an unknown mode name, a
command before any vehicle was heard) raises at once.

Signing (docs/spec/mavlink-notes.md "Message signing"): with a
:class:`companion.mavlink.signing.Signer`
(``signer=``, built from the mission's ``link.signing_key``) every packet we send is
signed and every packet received must carry a valid signature of that key with a fresh
timestamp. The codec checks each parsed packet itself (:meth:`Signer.check`); failures
are counted in ``rejected.unsigned``, ``rejected.bad_signature`` or
``rejected.replayed``, become a ``MessageRejected`` event and never reach a handler, so
no unauthenticated heartbeat can make a vehicle "connected". Without a signer, signed
packets are accepted without checking their signature.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.codec import MavlinkCodec
from companion.mavlink.commands import PendingRequests
from companion.mavlink.datagram import MAX_EVENTS, DatagramSession, EventQueue
from companion.mavlink.events import (
    ArmedChanged,
    HeartbeatLost,
    HeartbeatReceived,
    LandedStateChanged,
    ModeChanged,
    ParamValueReceived,
    SessionStatus,
    StatusText,
    VehicleConnected,
    VehicleTelemetry,
    VehicleTelemetryUpdated,
)
from companion.mavlink.modes import (
    ModeConfirmation,
    decode_mode,
    mode_command_params,
)
from companion.mavlink.plausibility import MotionGate
from companion.mavlink.protocol import (
    AUTOPILOT_COMPONENT_ID,
    AUTOPILOT_NAMES,
    COMMAND_RETRY_S,
    COMMAND_TRIES,
    COMPANION_COMPONENT_ID,
    DEFAULT_SYSTEM_ID,
    FRAME_LOCAL_NED,
    HEARTBEAT_PERIOD_S,
    HEARTBEAT_TIMEOUT_S,
    IN_PROGRESS_WAIT_S,
    LANDED_STATES,
    RESULT_NAMES,
    TYPE_MASK_VELOCITY,
    TYPE_MASK_VELOCITY_YAW,
    Addr,
    SessionError,
    heartbeat_message,
    next_heartbeat_s,
)
from companion.mavlink.session_commands import CommandVerbs
from companion.mavlink.signing import Signer
from companion.mavlink.stamp_order import (
    UINT32_MS,
    VEHICLE_MAX_LEAD_MS,
    StampOrder,
    order_rejection,
)
from companion.mavlink.timesync import (
    LOSS_WINDOW,
    RTT_MAX_S,
    RTT_WINDOW,
    TIMESYNC_PERIOD_S,
    RoundTripMeter,
)
from companion.mavlink.validation import (
    MAX_POSITION_M,
    MAX_SPEED_M_S,
    local_position_problem,
    text_field,
)

# MavlinkSession and SessionStatus, and the names defined here before the modules of
# this sub-package took them over (they stay importable from here)
__all__ = ["AUTOPILOT_COMPONENT_ID", "AUTOPILOT_NAMES", "COMMAND_RETRY_S", "COMMAND_TRIES",
           "COMPANION_COMPONENT_ID", "DEFAULT_SYSTEM_ID", "FRAME_LOCAL_NED", "HEARTBEAT_PERIOD_S",
           "HEARTBEAT_TIMEOUT_S", "IN_PROGRESS_WAIT_S", "LANDED_STATES", "LOSS_WINDOW",
           "MAX_EVENTS", "MAX_POSITION_M", "MAX_SPEED_M_S", "RESULT_NAMES", "RTT_MAX_S",
           "RTT_WINDOW", "TIMESYNC_PERIOD_S", "TYPE_MASK_VELOCITY", "TYPE_MASK_VELOCITY_YAW",
           "UINT32_MS", "Addr", "DatagramSession", "EventQueue", "MavlinkCodec", "MavlinkSession",
           "SessionError", "SessionStatus", "StampOrder", "decode_mode", "mode_command_params"]


class MavlinkSession(CommandVerbs, DatagramSession):
    """The protocol core of the vehicle link. See the module docstring."""

    def __init__(self, *, now_s: float = 0.0, system_id: int = DEFAULT_SYSTEM_ID,
                 component_id: int = COMPANION_COMPONENT_ID,
                 vehicle_system_id: int | None = None, signer: Signer | None = None,
                 ) -> None:
        """``vehicle_system_id`` restricts discovery to that system (None: the first);
        ``signer`` makes the link signed (see the module docstring)."""
        self._codec = MavlinkCodec(system_id, component_id, signer)
        self._start_s = float(now_s)
        self._events = EventQueue()
        self._out: list[tuple[bytes, Addr | None]] = []
        self._want_vehicle = vehicle_system_id
        self._next_heartbeat_s = float(now_s)
        self._requests = PendingRequests()
        self._next_id = 1
        self._statustext_id = 0
        # vehicle state
        self.vehicle_system: int | None = None
        self.vehicle_addr: Addr | None = None
        self.autopilot: str | None = None
        self.vehicle_type: int = mavlink2.MAV_TYPE_QUADROTOR
        self.connected = False
        self.last_heartbeat_s: float | None = None
        self.last_traffic_s: float | None = None  # last message of any kind from the vehicle
        self.mode: str | None = None
        self.mode_raw: str | None = None
        self.armed = False
        self.landed_state: str | None = None
        self.telemetry: VehicleTelemetry | None = None
        self.params: dict[str, float] = {}
        self.last_setpoint_s: float | None = None
        self._round_trips = RoundTripMeter(now_s)
        self._position_order = StampOrder(UINT32_MS, max_lead_ms=VEHICLE_MAX_LEAD_MS,
                                          zero_unstamped=False)
        self._position_gate = MotionGate()
        self._modes = ModeConfirmation()
        self._arming = ModeConfirmation()  # the same rule for the armed flag
        self._vehicle_addr_s = -math.inf  # last heartbeat from vehicle_addr

    # ------------------------------------------------------------------ the four verbs
    # (receive_datagram, next_event: DatagramSession)

    def datagrams_to_send(self, now_s: float) -> list[tuple[bytes, Addr | None]]:
        """Run due timers, then hand over queued packets with their destination.

        The destination is the address the vehicle's heartbeats come from, or ``None``
        before one was heard (the shell then uses its configured remote, if any).
        """
        self.handle_timer(now_s)
        out, self._out = self._out, []
        return out

    def get_timer(self) -> float:
        """The ``now_s`` at which :meth:`handle_timer` next has something to do."""
        t = self._next_heartbeat_s
        if self.vehicle_system is not None:
            t = min(t, self._round_trips.next_request_s)
        if self.connected and self.last_heartbeat_s is not None:
            t = min(t, self._alive_s() + HEARTBEAT_TIMEOUT_S)
        return self._requests.next_s(t)

    def handle_timer(self, now_s: float) -> None:
        """Heartbeat out, TIMESYNC out, heartbeat loss, command and parameter retries."""
        if self.vehicle_system is not None and now_s >= self._round_trips.next_request_s:
            self._queue(mavlink2.MAVLink_timesync_message(0, self._round_trips.request(now_s)))
        if now_s >= self._next_heartbeat_s:
            self._queue(heartbeat_message())
            self._next_heartbeat_s = next_heartbeat_s(self._next_heartbeat_s, now_s)
        if (self.connected and self.last_heartbeat_s is not None
                and now_s >= self._alive_s() + HEARTBEAT_TIMEOUT_S):
            self.connected = False
            self._events.put(HeartbeatLost(self.vehicle_system or 0,
                                           now_s - self.last_heartbeat_s))
        messages, events = self._requests.retry(now_s)
        for msg in messages:
            self._queue(msg)
        for event in events:
            self._events.put(event)

    # ------------------------------------------------------------------ state

    @property
    def system_id(self) -> int:
        return self._codec.system_id

    @property
    def component_id(self) -> int:
        return self._codec.component_id

    def status(self, now_s: float) -> SessionStatus:
        since = None if self.last_heartbeat_s is None else now_s - self.last_heartbeat_s
        return SessionStatus(self.connected, self.vehicle_system, self.autopilot, self.mode,
                             self.mode_raw, self.armed, self.landed_state, since)

    @property
    def events_dropped(self) -> int:
        return self._events.dropped

    def pending_commands(self) -> dict[int, int]:
        """MAV_CMD -> command_id of the commands still waiting for an ACK."""
        return {c.command: c.command_id for c in self._requests.commands.values()}

    @property
    def link_rtt_s(self) -> float | None:
        """The link's round trip, s (:attr:`RoundTripMeter.rtt_s`); None before one."""
        return self._round_trips.rtt_s

    @property
    def link_loss(self) -> float | None:
        """The link's one-way loss (:attr:`RoundTripMeter.loss`); None before 5 resolved."""
        return self._round_trips.loss

    # ------------------------------------------------------------------ internals
    def _accept(self) -> None:
        self._codec.counters.received += 1

    def _is_vehicle(self, m: mavlink2.MAVLink_message) -> bool:
        return (self.vehicle_system is not None
                and m.get_srcSystem() == self.vehicle_system
                and m.get_srcComponent() == AUTOPILOT_COMPONENT_ID)

    def _addressed_to_us(self, target_system: int, target_component: int) -> bool:
        return (target_system in (0, self.system_id)
                and target_component in (0, self.component_id))
    def _dispatch(self, m: mavlink2.MAVLink_message, addr: Addr | None, now_s: float) -> None:
        kind = m.get_type()
        if kind == "HEARTBEAT":
            self._on_heartbeat(m, addr, now_s)
            return
        if not self._is_vehicle(m):
            if self.vehicle_system is None and self._may_become_vehicle(m):
                self._accept()  # autopilot traffic ahead of its first heartbeat: not used
            else:
                self._reject("gated", "not from the tracked vehicle", m)
            return
        self.last_traffic_s = now_s  # any authenticated vehicle message keeps the link
        handler = _HANDLERS.get(kind)
        if handler is None:
            self._accept()  # well-formed vehicle traffic we have no use for
        else:
            handler(self, m, now_s)

    def _alive_s(self) -> float:
        """Last sign of life: a heartbeat or, once connected by one, any message of the
        vehicle. A lossy link (30 % loss drops three 1 Hz heartbeats in a row every
        half-minute) keeps the link while 50 Hz telemetry gets through."""
        assert self.last_heartbeat_s is not None
        return max(self.last_heartbeat_s, self.last_traffic_s or -math.inf)

    def _may_become_vehicle(self, m: mavlink2.MAVLink_message) -> bool:
        sys_id = m.get_srcSystem()
        return (m.get_srcComponent() == AUTOPILOT_COMPONENT_ID and sys_id not in (0, self.system_id)
                and (self._want_vehicle is None or sys_id == self._want_vehicle))

    def _on_heartbeat(self, m: mavlink2.MAVLink_message, addr: Addr | None,
                      now_s: float) -> None:
        sys_id, comp_id = m.get_srcSystem(), m.get_srcComponent()
        if self.vehicle_system is None:
            if not self._may_become_vehicle(m) or m.autopilot == mavlink2.MAV_AUTOPILOT_INVALID:
                self._reject("gated", "heartbeat not from an autopilot we track", m)
                return
            self.vehicle_system = sys_id
        elif not self._is_vehicle(m):
            self._reject("gated", "heartbeat of another system or component", m)
            return
        self._accept()
        self._follow_address(addr, now_s)
        self.autopilot = AUTOPILOT_NAMES.get(m.autopilot, "generic")
        self.vehicle_type = m.type
        was_connected, seen_before = self.connected, self.last_heartbeat_s is not None
        self.connected, self.last_heartbeat_s = True, now_s
        if not was_connected:
            self._events.put(VehicleConnected(sys_id, comp_id, self.autopilot, seen_before))
        mode, raw = decode_mode(self.autopilot, m.base_mode, m.custom_mode, m.type)
        armed = bool(m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
        self._events.put(HeartbeatReceived(sys_id, comp_id, self.autopilot, mode, armed, raw,
                                           m.base_mode, m.custom_mode, m.type))
        if self._modes.decide(self.mode, mode, raw, now_s):  # else: waits to be confirmed
            self._take_mode(mode, raw)
        arming = "armed" if armed else "disarmed"
        if self._arming.decide(None if not seen_before else _ARMING[self.armed], arming,
                               arming, now_s):
            self._take_armed(armed, not seen_before)
        if self._modes.wants_heartbeat(now_s) | self._arming.wants_heartbeat(now_s):
            # a claim waits: the autopilot's answer confirms it or not
            self.send_command(mavlink2.MAV_CMD_REQUEST_MESSAGE,
                              (float(mavlink2.MAVLINK_MSG_ID_HEARTBEAT),), now_s=now_s)

    def _follow_address(self, addr: Addr | None, now_s: float) -> None:
        """Replies go where the vehicle's heartbeats come from; another address takes
        over only after the current one sent none for HEARTBEAT_TIMEOUT_S (an impostor
        cannot divert our commands while the vehicle's heartbeats flow)."""
        if addr is None:
            return
        if (self.vehicle_addr is None or addr == self.vehicle_addr
                or now_s - self._vehicle_addr_s > HEARTBEAT_TIMEOUT_S):
            self.vehicle_addr, self._vehicle_addr_s = addr, now_s

    def _take_armed(self, armed: bool, first: bool) -> None:
        if armed != self.armed or first:
            self._events.put(ArmedChanged(armed))
        self.armed = armed

    def _take_mode(self, mode: str, raw: str) -> None:
        if mode != self.mode:
            self._events.put(ModeChanged(self.mode, mode))
        self.mode, self.mode_raw = mode, raw

    def _on_local_position(self, m: mavlink2.MAVLink_message, now_s: float) -> None:
        p = np.array([m.x, m.y, m.z], dtype=float)
        v = np.array([m.vx, m.vy, m.vz], dtype=float)
        problem = local_position_problem(p, v)
        if problem is not None:
            self._reject("invalid_values", problem, m)
            return
        jump = self._position_gate.problem(p, now_s)
        if jump is not None:  # no vehicle moves like that: an impostor or a glitch
            self._codec.counters.implausible += 1
            self._reject("invalid_values", f"LOCAL_POSITION_NED implausible: {jump}", m)
            return
        why = self._position_order.check(int(m.time_boot_ms), now_s)
        if why is not None:  # a duplicate, reordered or forged stamp: never overwrites
            self._reject(order_rejection(why), f"LOCAL_POSITION_NED {why}", m)
            return
        self._position_gate.take(p, now_s)
        self._accept()
        self.telemetry = VehicleTelemetry(now_s, p, v, int(m.time_boot_ms))
        self._events.put(VehicleTelemetryUpdated(self.telemetry))

    def _on_extended_sys_state(self, m: mavlink2.MAVLink_message, now_s: float) -> None:
        state = LANDED_STATES.get(m.landed_state)
        if state is None:
            self._reject("invalid_values", f"landed_state {m.landed_state}", m)
            return
        self._accept()
        if state != self.landed_state:
            self._events.put(LandedStateChanged(self.landed_state, state))
            self.landed_state = state

    def _on_command_ack(self, m: mavlink2.MAVLink_message, now_s: float) -> None:
        if not self._addressed_to_us(m.target_system, m.target_component):
            self._reject("gated", "COMMAND_ACK for another client", m)
            return
        self._accept()
        acked = self._requests.on_command_ack(m.command, m.result, now_s)
        if acked is not None:
            self._events.put(acked)
            if acked.command == mavlink2.MAV_CMD_REQUEST_MESSAGE:
                self._modes.heartbeat_answered()
                self._arming.heartbeat_answered()
            if (acked.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
                    and acked.result == mavlink2.MAV_RESULT_ACCEPTED):
                arm_claim = self._arming.acknowledged()
                if arm_claim is not None:
                    self._take_armed(arm_claim.mode == "armed", False)
            if acked.command in _MODE_COMMANDS and acked.result == mavlink2.MAV_RESULT_ACCEPTED:
                claim = self._modes.acknowledged()  # the vehicle may have shown it already
                if claim is not None:
                    self._take_mode(claim.mode, claim.raw)

    def _on_param_value(self, m: mavlink2.MAVLink_message, now_s: float) -> None:
        name = text_field(m.param_id, "ascii")
        if not math.isfinite(m.param_value):
            self._reject("invalid_values", f"non-finite PARAM_VALUE {name}", m)
            return
        self._accept()
        value = float(m.param_value)
        self.params[name] = value
        self._events.put(ParamValueReceived(name, value, m.param_type))
        resolved = self._requests.on_param_value(name, value)
        if resolved is not None:
            self._events.put(resolved)

    def _on_timesync(self, m: mavlink2.MAVLink_message, now_s: float) -> None:
        """A reply to one of our requests gives a round trip (:class:`RoundTripMeter`)."""
        self._round_trips.on_timesync(m.tc1, m.ts1, now_s)
        self._accept()

    def _on_statustext(self, m: mavlink2.MAVLink_message, now_s: float) -> None:
        text = text_field(m.text, "utf-8")
        self._accept()
        self._events.put(StatusText(int(m.severity), text, m.get_srcSystem(),
                                    m.get_srcComponent()))


_ARMING = {True: "armed", False: "disarmed"}
_MODE_COMMANDS = frozenset({mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_CMD_NAV_TAKEOFF,
                            mavlink2.MAV_CMD_NAV_LAND})
_HANDLERS = {
    "LOCAL_POSITION_NED": MavlinkSession._on_local_position,
    "EXTENDED_SYS_STATE": MavlinkSession._on_extended_sys_state,
    "COMMAND_ACK": MavlinkSession._on_command_ack,
    "PARAM_VALUE": MavlinkSession._on_param_value,
    "STATUSTEXT": MavlinkSession._on_statustext,
    "TIMESYNC": MavlinkSession._on_timesync,
}
