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
* Modes ("Modes"): decoded with pymavlink's tables (``mavutil.interpret_px4_mode``,
  ``mavutil.px4_map``, ``mavutil.mode_mapping_acm``) and normalized to ``offboard``
  (PX4 OFFBOARD, ArduPilot GUIDED), ``hold`` (PX4 AUTO.LOITER, ArduPilot LOITER and
  BRAKE), ``takeoff``, ``land``, ``rtl``, else the raw name. A heartbeat without
  MAV_MODE_FLAG_CUSTOM_MODE_ENABLED reads as ``unknown``. Mode changes go out as
  MAV_CMD_DO_SET_MODE: PX4 p1 = 1 | 128-if-armed, p2 = main mode, p3 = sub mode;
  ArduPilot p1 = 1, p2 = custom mode.
* Commands ("Modes"): COMMAND_LONG, 4 tries 0.5 s apart (``confirmation`` counts the
  retries), resolved by COMMAND_ACK. There are no futures here: ``send_command``
  returns a ``command_id`` and a :class:`~companion.mavlink.events.CommandAcked` or
  :class:`~companion.mavlink.events.CommandTimedOut` event closes it. PARAM_SET is retried the
  same way until the PARAM_VALUE echo (PX4 take-off sets MIS_TAKEOFF_ALT first).
* Setpoints ("Offboard / guided velocity control"): SET_POSITION_TARGET_LOCAL_NED,
  frame MAV_FRAME_LOCAL_NED (1), type_mask 3527 (velocity only) or 2503 (velocity and
  absolute yaw in radians).
* Telemetry: LOCAL_POSITION_NED stays NED at this boundary (``guidance.frames`` is the
  only place frames meet); EXTENDED_SYS_STATE gives the landed state.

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
from collections import deque
from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.events import (
    ArmedChanged,
    CommandAcked,
    CommandTimedOut,
    Event,
    HeartbeatLost,
    HeartbeatReceived,
    LandedStateChanged,
    LinkCounters,
    MessageRejected,
    ModeChanged,
    ParamSetResolved,
    ParamSetTimedOut,
    ParamValueReceived,
    StatusText,
    VehicleConnected,
    VehicleTelemetry,
    VehicleTelemetryUpdated,
)
from companion.mavlink.signing import Signer

Addr = Hashable  # whatever the shell passes as a peer address, e.g. ("127.0.0.1", 14540)

DEFAULT_SYSTEM_ID = 245
COMPANION_COMPONENT_ID = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
AUTOPILOT_COMPONENT_ID = 1  # MAV_COMP_ID_AUTOPILOT1

HEARTBEAT_PERIOD_S = 1.0
HEARTBEAT_TIMEOUT_S = 3.0
# TIMESYNC round trips (docs/spec/mavlink-notes.md: PX4 and ArduPilot answer tc1 = their clock):
# the collision guard adds the link's round trip to its stop time
TIMESYNC_PERIOD_S = 1.0
RTT_WINDOW = 10  # the round trip reported is the largest of the last 10 (conservative)
RTT_MAX_S = 3.0  # a reply later than this is not a round trip of this link (lost)
LOSS_WINDOW = 20  # round-trip loss: the share of the last 20 requests not answered
COMMAND_TRIES = 4
COMMAND_RETRY_S = 0.5
IN_PROGRESS_WAIT_S = 3.0  # after MAV_RESULT_IN_PROGRESS: no more retries, wait this long

FRAME_LOCAL_NED = mavlink2.MAV_FRAME_LOCAL_NED  # 1
TYPE_MASK_VELOCITY = 3527  # 0x0DC7: ignore position, acceleration, yaw, yaw rate
TYPE_MASK_VELOCITY_YAW = 2503  # 0x09C7: velocity plus absolute yaw (what MAVSDK sends)

MAX_EVENTS = 10_000  # bounded event queue; the oldest are dropped if nobody reads
MAX_POSITION_M = 1.0e6  # |local position| beyond this is impossible for a multirotor
MAX_SPEED_M_S = 500.0  # |velocity| beyond this is impossible

AUTOPILOT_NAMES = {mavlink2.MAV_AUTOPILOT_PX4: "px4", mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA:
                   "ardupilot"}
LANDED_STATES = {0: "undefined", 1: "on_ground", 2: "in_air", 3: "takeoff", 4: "landing"}
RESULT_NAMES = {k: v.name.removeprefix("MAV_RESULT_")
                for k, v in mavlink2.enums["MAV_RESULT"].items()}

# normalized name -> pymavlink table name, per dialect (docs/spec/mavlink-notes.md "Modes")
_PX4_NORMALIZED = {"OFFBOARD": "offboard", "LOITER": "hold", "TAKEOFF": "takeoff",
                   "LAND": "land", "RTL": "rtl", "UNKNOWN": "unknown"}
_ARDUPILOT_NORMALIZED = {"GUIDED": "offboard", "LOITER": "hold", "BRAKE": "hold",
                         "LAND": "land", "RTL": "rtl"}
_PX4_REQUEST = {"offboard": "OFFBOARD", "hold": "LOITER", "takeoff": "TAKEOFF",
                "land": "LAND", "rtl": "RTL"}
_ARDUPILOT_REQUEST = {"offboard": "GUIDED", "hold": "LOITER", "land": "LAND", "rtl": "RTL"}


class SessionError(RuntimeError):
    """A caller's mistake that is not a bad value (those raise ValueError)."""


def decode_mode(autopilot: str, base_mode: int, custom_mode: int,
                vehicle_type: int = mavlink2.MAV_TYPE_QUADROTOR) -> tuple[str, str]:
    """``(normalized, raw)`` flight-mode names of a heartbeat (docs/spec/mavlink-notes.md "Modes").

    >>> decode_mode("px4", 1 | 128, 393216)
    ('offboard', 'OFFBOARD')
    >>> decode_mode("ardupilot", 1, 17)
    ('hold', 'BRAKE')
    """
    if not base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return "unknown", "UNKNOWN"
    if autopilot == "px4":
        raw = mavutil.interpret_px4_mode(base_mode, custom_mode)
        return _PX4_NORMALIZED.get(raw, raw), raw
    if autopilot == "ardupilot":
        table = mavutil.mode_mapping_bynumber(vehicle_type) or mavutil.mode_mapping_acm
        raw = table.get(custom_mode, f"Mode({custom_mode})")
        return _ARDUPILOT_NORMALIZED.get(raw, raw), raw
    return "unknown", f"Mode({custom_mode})"


def mode_command_params(autopilot: str, mode: str, armed: bool,
                        vehicle_type: int = mavlink2.MAV_TYPE_QUADROTOR) -> tuple[float, ...]:
    """DO_SET_MODE p1..p3 for a normalized or raw mode name (docs/spec/mavlink-notes.md "Modes").

    PX4: ``(1 | 128-if-armed, main mode, sub mode)`` from ``mavutil.px4_map``.
    ArduPilot: ``(1, custom mode, 0)`` from ``mavutil.mode_mapping_acm`` (or the table
    of the vehicle type). Raises ValueError for a mode the dialect does not have.
    """
    if autopilot == "px4":
        name = _PX4_REQUEST.get(mode, mode)
        if name not in mavutil.px4_map:
            raise ValueError(f"PX4 has no mode {mode!r}")
        _, main, sub = mavutil.px4_map[name]
        p1 = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        return float(p1), float(main), float(sub)
    if autopilot == "ardupilot":
        name = _ARDUPILOT_REQUEST.get(mode, mode)
        table = mavutil.mode_mapping_byname(vehicle_type) or {
            v: k for k, v in mavutil.mode_mapping_acm.items()}
        if name not in table:
            raise ValueError(f"ArduPilot has no mode {mode!r}")
        return float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(table[name]), 0.0
    raise SessionError(f"cannot set a mode on autopilot {autopilot!r}")


class MavlinkCodec:
    """pymavlink's generated ``MAVLink`` class used only to parse and to pack.

    Parsing uses ``robust_parsing`` (bad bytes become BAD_DATA, never an exception).
    Each UDP datagram is parsed on its own: bytes a datagram leaves unparsed (a
    truncated packet) are dropped with it, so they cannot corrupt the next datagram.
    Packing does what ``MAVLink.send`` does without its ``file``: pack, bump ``seq``.
    With a ``signer``, packing signs and :meth:`authenticate` checks each parsed packet.
    """

    def __init__(self, system_id: int, component_id: int, signer: Signer | None = None,
                 ) -> None:
        if not (1 <= system_id <= 255 and 0 <= component_id <= 255):
            raise ValueError(f"bad MAVLink identity {system_id}/{component_id}")
        self.system_id = system_id
        self.component_id = component_id
        self._tx = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._rx = self._new_parser()
        self.counters = LinkCounters()
        self.signer = signer
        if signer is not None:
            signer.attach(self._tx)

    def authenticate(self, m: mavlink2.MAVLink_message) -> str | None:
        """The ``rejected`` reason of a parsed message under signing, None if good."""
        if self.signer is None:
            return None
        return self.signer.check(m.get_msgbuf())

    def close(self) -> None:
        """Persist the signing timestamp (if signing)."""
        if self.signer is not None:
            self.signer.close()

    @staticmethod
    def _new_parser() -> mavlink2.MAVLink:
        rx = mavlink2.MAVLink(None)
        rx.robust_parsing = True
        return rx

    def decode(self, data: bytes) -> tuple[list[mavlink2.MAVLink_message], str | None]:
        """Messages of one datagram, and why part of it was malformed (None if clean)."""
        bad: str | None = None
        try:
            found = self._rx.parse_buffer(bytes(data)) or []
        except Exception as exc:  # hostile input never raises (docs/spec/style-anchors.md §1)
            found, bad = [], f"parser error: {exc}"
        good = []
        for m in found:
            if isinstance(m, mavlink2.MAVLink_bad_data):
                bad = bad or str(m.reason)
            elif isinstance(m, mavlink2.MAVLink_unknown):
                bad = bad or f"unknown message {m.get_type()}"
            else:
                good.append(m)
        if self._rx.buf_len() > 0:
            bad = bad or "truncated packet"
        if bad is not None:
            self._rx = self._new_parser()
        return good, bad

    def pack(self, msg: mavlink2.MAVLink_message) -> bytes:
        if self.signer is not None:
            self.signer.before_pack(self._tx)
        buf = msg.pack(self._tx)
        self._tx.seq = (self._tx.seq + 1) % 256
        return bytes(buf)


class EventQueue:
    """Bounded FIFO of events; when full, the oldest is dropped and counted."""

    def __init__(self) -> None:
        self._q: deque[Event] = deque(maxlen=MAX_EVENTS)
        self.dropped = 0

    def put(self, event: Event) -> None:
        if len(self._q) == self._q.maxlen:
            self.dropped += 1
        self._q.append(event)

    def get(self) -> Event | None:
        return self._q.popleft() if self._q else None


@dataclass
class _PendingCommand:
    command_id: int
    command: int
    params: tuple[float, ...]  # 7
    target: tuple[int, int]
    attempts: int
    next_s: float
    in_progress: bool = False


@dataclass
class _PendingParam:
    request_id: int
    name: str
    value: float
    param_type: int
    target: tuple[int, int]
    attempts: int
    next_s: float


@dataclass(frozen=True)
class SessionStatus:
    """What the session knows about the vehicle right now."""

    connected: bool
    system_id: int | None
    autopilot: str | None  # "px4" | "ardupilot" | "generic" | None before discovery
    mode: str | None
    mode_raw: str | None
    armed: bool
    landed_state: str | None  # see events.LandedStateChanged
    since_heartbeat_s: float | None


class DatagramSession:
    """What every session does with datagrams, whatever it listens to: decode with its
    :class:`MavlinkCodec`, authenticate under signing, count and report what it
    refuses, and hand the rest to the subclass's ``_dispatch(m, addr, now_s)``.
    Subclasses set ``self._codec`` and ``self._events``."""

    _codec: MavlinkCodec
    _events: EventQueue

    def receive_datagram(self, data: bytes, addr: Addr | None, now_s: float) -> None:
        """Feed one UDP datagram. Never raises on its content."""
        messages, bad = self._codec.decode(data)
        if bad is not None:
            self._reject("malformed", bad)
        for m in messages:
            reason = self._codec.authenticate(m)
            if reason is not None:
                self._reject(reason, "signing", m)
            else:
                self._dispatch(m, addr, now_s)

    def close(self) -> None:
        """Persist the signing timestamp; the session must not be used afterwards."""
        self._codec.close()

    def next_event(self) -> Event | None:
        return self._events.get()

    def counters(self) -> dict[str, object]:
        """docs/spec/cli.md ``link`` counters: ``received`` and ``rejected{...}``."""
        return self._codec.counters.as_dict()

    def _dispatch(self, m: mavlink2.MAVLink_message, addr: Addr | None, now_s: float) -> None:
        raise NotImplementedError

    def _reject(self, reason: str, detail: str = "", m: mavlink2.MAVLink_message | None = None,
                ) -> None:
        self._codec.counters.rejected[reason] += 1
        if m is None:
            self._events.put(MessageRejected(reason, detail))
        else:
            self._events.put(MessageRejected(reason, detail, m.get_type(), m.get_srcSystem(),
                                             m.get_srcComponent()))


class StampOrder:
    """Refuses telemetry whose own timestamp (ms) goes backwards or repeats.

    A duplicated or reordered datagram (a lossy radio, a router) carries an old
    ``time_boot_ms`` / ``timestamp``: it must not overwrite newer data. A timestamp of 0
    means "not stamped" (some sources never stamp) and always passes. ``wrap_ms``
    (2^32 for the uint32 ``time_boot_ms``) compares modulo the counter's range, so the
    49.7-day wrap is a step forward. A source that rebooted starts again from a small
    stamp: after ``RESTART_AFTER`` refused stamps in a row that rise among themselves
    and lie more than ``RESTART_BACK_MS`` behind, the new clock is the reference (a
    flushed burst of stale datagrams is not a restart: it lies just behind).
    """

    RESTART_AFTER = 5
    RESTART_BACK_MS = 10_000

    def __init__(self, wrap_ms: int | None = None) -> None:
        self.wrap_ms = wrap_ms
        self.last_ms: int | None = None
        self._refused: list[int] = []

    def _ahead(self, a: int, b: int) -> int:
        """``a - b``, modulo the counter's range where it wraps (in (-wrap/2, wrap/2])."""
        d = a - b
        if self.wrap_ms is not None:
            d %= self.wrap_ms
            if d > self.wrap_ms // 2:
                d -= self.wrap_ms
        return d

    def check(self, stamp_ms: int) -> str | None:
        """None to accept, else why not ("timestamp went backwards" / "duplicate")."""
        if stamp_ms == 0:
            return None
        if self.last_ms is None or self._ahead(stamp_ms, self.last_ms) > 0:
            self.last_ms, self._refused = stamp_ms, []
            return None
        if self._refused and self._ahead(stamp_ms, self._refused[-1]) <= 0:
            self._refused = []  # not a new clock running: stale data
        self._refused.append(stamp_ms)
        if (len(self._refused) >= self.RESTART_AFTER
                and self._ahead(self.last_ms, self._refused[0]) > self.RESTART_BACK_MS):
            self.last_ms, self._refused = stamp_ms, []  # the source restarted
            return None
        return "duplicate" if stamp_ms == self.last_ms else "timestamp went backwards"


UINT32_MS = 1 << 32


class MavlinkSession(DatagramSession):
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
        self._commands: dict[int, _PendingCommand] = {}  # by MAV_CMD (acks carry no id)
        self._params: dict[str, _PendingParam] = {}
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
        self._next_timesync_s = float(now_s)
        self._timesync_sent: dict[int, float] = {}  # our ts1 (ns) -> when sent
        self._rtt_samples: deque[float] = deque(maxlen=RTT_WINDOW)
        self._timesync_answered: deque[bool] = deque(maxlen=LOSS_WINDOW)
        self._position_order = StampOrder(UINT32_MS)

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
            t = min(t, self._next_timesync_s)
        if self.connected and self.last_heartbeat_s is not None:
            t = min(t, self._alive_s() + HEARTBEAT_TIMEOUT_S)
        for p in (*self._commands.values(), *self._params.values()):
            t = min(t, p.next_s)
        return t

    def handle_timer(self, now_s: float) -> None:
        """Heartbeat out, TIMESYNC out, heartbeat loss, command and parameter retries."""
        if self.vehicle_system is not None and now_s >= self._next_timesync_s:
            ts1 = round(now_s * 1e9)
            self._queue(mavlink2.MAVLink_timesync_message(0, ts1))
            self._timesync_sent[ts1] = now_s
            for old in [k for k, t in self._timesync_sent.items() if now_s - t > RTT_MAX_S]:
                del self._timesync_sent[old]
                self._timesync_answered.append(False)
            self._next_timesync_s = now_s + TIMESYNC_PERIOD_S
        if now_s >= self._next_heartbeat_s:
            self._queue(mavlink2.MAVLink_heartbeat_message(
                mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID,
                0, 0, mavlink2.MAV_STATE_ACTIVE, 3))
            # keep the 1 Hz grid; skip beats missed while we were not called
            self._next_heartbeat_s = max(self._next_heartbeat_s + HEARTBEAT_PERIOD_S,
                                         now_s + 0.5 * HEARTBEAT_PERIOD_S)
        if (self.connected and self.last_heartbeat_s is not None
                and now_s >= self._alive_s() + HEARTBEAT_TIMEOUT_S):
            self.connected = False
            self._events.put(HeartbeatLost(self.vehicle_system or 0,
                                           now_s - self.last_heartbeat_s))
        for cmd in list(self._commands.values()):
            if now_s < cmd.next_s:
                continue
            if cmd.attempts >= COMMAND_TRIES or cmd.in_progress:
                del self._commands[cmd.command]
                self._events.put(CommandTimedOut(cmd.command_id, cmd.command, cmd.attempts))
            else:
                self._send_command_long(cmd, confirmation=cmd.attempts)
                cmd.attempts += 1
                cmd.next_s = now_s + COMMAND_RETRY_S
        for p in list(self._params.values()):
            if now_s < p.next_s:
                continue
            if p.attempts >= COMMAND_TRIES:
                del self._params[p.name]
                self._events.put(ParamSetTimedOut(p.request_id, p.name, p.attempts))
            else:
                self._send_param_set(p)
                p.attempts += 1
                p.next_s = now_s + COMMAND_RETRY_S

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
        return {c.command: c.command_id for c in self._commands.values()}

    # ------------------------------------------------------------------ commands out

    def send_command(self, command: int, params: Sequence[float] = (), *, now_s: float,
                     target_component: int = AUTOPILOT_COMPONENT_ID) -> int:
        """Queue a COMMAND_LONG (retried 4 x 0.5 s); returns its ``command_id``.

        ``params`` are p1..p7 (missing ones are 0). A second command with the same
        MAV_CMD while the first still waits supersedes it (COMMAND_ACK does not say
        which one it answers): the first ends with ``CommandTimedOut(reason=
        "superseded")``.
        """
        target = (self._require_vehicle(), target_component)
        p = tuple(float(x) for x in params)
        if len(p) > 7:
            raise ValueError("COMMAND_LONG has 7 parameters")
        p = p + (0.0,) * (7 - len(p))
        old = self._commands.pop(int(command), None)
        if old is not None:
            self._events.put(CommandTimedOut(old.command_id, old.command, old.attempts,
                                             "superseded"))
        cmd = _PendingCommand(self._new_id(), int(command), p, target, 1,
                              now_s + COMMAND_RETRY_S)
        self._commands[cmd.command] = cmd
        self._send_command_long(cmd, confirmation=0)
        return cmd.command_id

    def set_mode(self, mode: str, *, now_s: float) -> int:
        """MAV_CMD_DO_SET_MODE for a normalized (``offboard``, ``hold``, ...) or raw name."""
        self._require_vehicle()
        params = mode_command_params(self.autopilot or "generic", mode, self.armed,
                                     self.vehicle_type)
        return self.send_command(mavlink2.MAV_CMD_DO_SET_MODE, params, now_s=now_s)

    def arm(self, *, now_s: float) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM p1 = 1 (docs/spec/mavlink-notes.md "Modes")."""
        return self.send_command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), now_s=now_s)

    def disarm(self, *, now_s: float) -> int:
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
        nan = math.nan
        if self.autopilot == "px4":
            params = (nan, 0.0, 0.0, nan, nan, nan, nan)
        else:
            params = (0.0, 0.0, 0.0, nan, 0.0, 0.0, float(alt_m))
        return self.send_command(mavlink2.MAV_CMD_NAV_TAKEOFF, params, now_s=now_s)

    def land(self, *, now_s: float) -> int:
        """MAV_CMD_NAV_LAND (21) at the current position."""
        nan = math.nan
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
        p = _PendingParam(self._new_id(), name, float(value), param_type, target, 1,
                          now_s + COMMAND_RETRY_S)
        self._params[name] = p
        self._send_param_set(p)
        return p.request_id

    def send_velocity_ned(self, v_ned_m_s: Sequence[float] | np.ndarray,
                          yaw_rad: float | None = None, *, now_s: float) -> None:
        """SET_POSITION_TARGET_LOCAL_NED, frame 1, mask 3527 (2503 with a yaw)."""
        v = np.asarray(v_ned_m_s, dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise ValueError(f"velocity setpoint must be 3 finite numbers, got {v_ned_m_s!r}")
        if yaw_rad is not None and not math.isfinite(yaw_rad):
            raise ValueError(f"yaw must be finite, got {yaw_rad}")
        ts, tc = self._require_vehicle(), AUTOPILOT_COMPONENT_ID
        mask = TYPE_MASK_VELOCITY if yaw_rad is None else TYPE_MASK_VELOCITY_YAW
        self._queue(mavlink2.MAVLink_set_position_target_local_ned_message(
            self._time_boot_ms(now_s), ts, tc, FRAME_LOCAL_NED, mask, 0.0, 0.0, 0.0,
            float(v[0]), float(v[1]), float(v[2]), 0.0, 0.0, 0.0,
            0.0 if yaw_rad is None else float(yaw_rad), 0.0))
        self.last_setpoint_s = now_s

    def send_statustext(self, text: str, severity: int = mavlink2.MAV_SEVERITY_INFO, *,
                        now_s: float) -> None:
        """STATUSTEXT; text longer than 50 bytes goes out in MAVLink 2 chunks."""
        del now_s  # no time stamp in STATUSTEXT; kept for a uniform signature
        if not 0 <= severity <= 7:
            raise ValueError(f"MAV_SEVERITY is 0..7, got {severity}")
        data = text.encode("utf-8", errors="replace")
        if len(data) <= 50:
            self._queue(mavlink2.MAVLink_statustext_message(severity, data, 0, 0))
            return
        self._statustext_id = self._statustext_id % 65535 + 1
        chunks = [data[i:i + 50] for i in range(0, len(data), 50)]
        for seq, chunk in enumerate(chunks):
            self._queue(mavlink2.MAVLink_statustext_message(
                severity, chunk, self._statustext_id, seq))

    # ------------------------------------------------------------------ internals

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

    def _send_command_long(self, cmd: _PendingCommand, confirmation: int) -> None:
        self._queue(mavlink2.MAVLink_command_long_message(
            cmd.target[0], cmd.target[1], cmd.command, min(confirmation, 255), *cmd.params))

    def _send_param_set(self, p: _PendingParam) -> None:
        self._queue(mavlink2.MAVLink_param_set_message(
            p.target[0], p.target[1], p.name.encode("ascii"), p.value, p.param_type))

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
        self.vehicle_addr = addr if addr is not None else self.vehicle_addr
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
        if mode != self.mode:
            self._events.put(ModeChanged(self.mode, mode))
        if armed != self.armed or not seen_before:
            self._events.put(ArmedChanged(armed))
        self.mode, self.mode_raw, self.armed = mode, raw, armed

    def _on_local_position(self, m: mavlink2.MAVLink_message, now_s: float) -> None:
        p = np.array([m.x, m.y, m.z], dtype=float)
        v = np.array([m.vx, m.vy, m.vz], dtype=float)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
            self._reject("invalid_values", "non-finite LOCAL_POSITION_NED", m)
            return
        if np.linalg.norm(p) > MAX_POSITION_M or np.linalg.norm(v) > MAX_SPEED_M_S:
            self._reject("invalid_values", "impossible LOCAL_POSITION_NED", m)
            return
        why = self._position_order.check(int(m.time_boot_ms))
        if why is not None:  # a duplicate or reordered sample: never overwrite newer data
            self._reject("gated" if why == "duplicate" else "invalid_values",
                         f"LOCAL_POSITION_NED {why}", m)
            return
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
        cmd = self._commands.get(m.command)
        if cmd is None:
            return  # the answer to a retry of a command already resolved
        if m.result == mavlink2.MAV_RESULT_IN_PROGRESS:
            cmd.in_progress, cmd.next_s = True, now_s + IN_PROGRESS_WAIT_S
            return
        del self._commands[m.command]
        self._events.put(CommandAcked(cmd.command_id, cmd.command, m.result,
                                      RESULT_NAMES.get(m.result, str(m.result)), cmd.attempts))

    def _on_param_value(self, m: mavlink2.MAVLink_message, now_s: float) -> None:
        name = m.param_id if isinstance(m.param_id, str) else bytes(m.param_id).decode(
            "ascii", errors="replace")
        name = name.rstrip("\x00")
        if not math.isfinite(m.param_value):
            self._reject("invalid_values", f"non-finite PARAM_VALUE {name}", m)
            return
        self._accept()
        value = float(m.param_value)
        self.params[name] = value
        self._events.put(ParamValueReceived(name, value, m.param_type))
        pending = self._params.pop(name, None)
        if pending is not None:
            self._events.put(ParamSetResolved(pending.request_id, name, value, pending.value))

    def _on_timesync(self, m: mavlink2.MAVLink_message, now_s: float) -> None:
        """A reply (``tc1 != 0``) to one of our requests gives a round trip; requests
        from the vehicle and replies to requests we did not send are not used."""
        sent = self._timesync_sent.pop(int(m.ts1), None) if m.tc1 != 0 else None
        if sent is None:
            self._accept()
            return
        rtt = now_s - sent
        if 0.0 <= rtt <= RTT_MAX_S:
            self._rtt_samples.append(rtt)
            self._timesync_answered.append(True)
        else:
            self._timesync_answered.append(False)  # too late to be of use: lost
        self._accept()

    @property
    def link_rtt_s(self) -> float | None:
        """The vehicle link's round trip (largest of the last RTT_WINDOW TIMESYNC
        exchanges), s; None before the first reply."""
        return max(self._rtt_samples) if self._rtt_samples else None

    @property
    def link_loss(self) -> float | None:
        """The one-way packet loss implied by the TIMESYNC requests of the last
        LOSS_WINDOW that were not answered within RTT_MAX_S (a round trip crosses the
        link twice: ``1 - sqrt(1 - round_trip_loss)``); None before 5 were resolved."""
        n = len(self._timesync_answered)
        if n < 5:
            return None
        round_trip = 1.0 - sum(self._timesync_answered) / n
        return 1.0 - math.sqrt(max(0.0, 1.0 - round_trip))

    def _on_statustext(self, m: mavlink2.MAVLink_message, now_s: float) -> None:
        text = m.text if isinstance(m.text, str) else bytes(m.text).decode("utf-8", "replace")
        self._accept()
        self._events.put(StatusText(int(m.severity), text.rstrip("\x00"), m.get_srcSystem(),
                                    m.get_srcComponent()))


_HANDLERS = {
    "LOCAL_POSITION_NED": MavlinkSession._on_local_position,
    "EXTENDED_SYS_STATE": MavlinkSession._on_extended_sys_state,
    "COMMAND_ACK": MavlinkSession._on_command_ack,
    "PARAM_VALUE": MavlinkSession._on_param_value,
    "STATUSTEXT": MavlinkSession._on_statustext,
    "TIMESYNC": MavlinkSession._on_timesync,
}
