"""The default vehicle link: :class:`~companion.mavlink.session.MavlinkSession` in an asyncio shell.

This module is the only place with sockets for the pymavlink backend (docs/spec/style-anchors.md
§1): a :class:`_UdpShell` (asyncio ``DatagramProtocol``) feeds a sans-I/O core, sends
what it hands back and arms one ``loop.call_at`` timer at ``core.get_timer()``. It
uses the loop's monotonic ``loop.time()`` only; the tlog's wall-clock stamps are that
clock plus an offset read once when the file is opened.

URLs (MAVSDK style, docs/spec/mavlink-notes.md "Identities and ports"): ``udpin://HOST:PORT`` binds
and replies to the vehicle's address (before a vehicle was heard: to the last sender);
``udpout://HOST:PORT`` sends to that address from an ephemeral port.

The same shell carries :class:`~companion.mavlink.target_session.TargetSession` on a second
socket: :class:`PymavlinkTargetSource`, which both backends use for the target.

A tlog (``tlog_path``) is what ``mavutil.mavlink_connection(path)`` and mavlogdump
read: for every datagram received or sent, an 8-byte big-endian microsecond Unix
time stamp followed by the raw bytes; flushed at least once a second.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import struct
import time
from collections.abc import AsyncIterator, Callable, Sequence
from pathlib import Path
from typing import Any, BinaryIO, Protocol, cast

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.link.interface import (
    LinkError,
    LinkTimeout,
    Pulse,
    VehicleStatus,
    parse_udp_url,
    takeoff_tolerance_m,
)
from companion.mavlink.events import (
    CommandAcked,
    CommandTimedOut,
    Event,
    LinkCounters,
    ParamSetResolved,
    ParamSetTimedOut,
    TargetMeasured,
    TargetMeasurement,
    VehicleTelemetry,
    VehicleTelemetryUpdated,
)
from companion.mavlink.session import (
    COMPANION_COMPONENT_ID,
    DEFAULT_SYSTEM_ID,
    Addr,
    MavlinkSession,
    SessionError,
)
from companion.mavlink.signing import Signer
from companion.mavlink.target_session import TargetSession
from companion.mission.model import LinkSpec
from guidance.geodesy import GeodeticOrigin

SETPOINT_FRESH_S = 1.0  # start_offboard needs a setpoint at most this old
TAKEOFF_SETTLED_M_S = 0.1  # take-off done: near the altitude and no longer climbing
TLOG_FLUSH_S = 1.0
CONNECT_SETTLE_S = 2.0  # connect() waits this long at most for position and landed state


class _Core(Protocol):
    def receive_datagram(self, data: bytes, addr: Addr | None, now_s: float) -> None: ...
    def datagrams_to_send(self, now_s: float) -> list[tuple[bytes, Addr | None]]: ...
    def get_timer(self) -> float: ...
    def next_event(self) -> Event | None: ...


class TlogWriter:
    """MAVLink telemetry log: ``>Q`` Unix microseconds + raw packet, per datagram."""

    def __init__(self, path: str | Path, now_s: float) -> None:
        self.path = Path(path)
        self._file: BinaryIO | None = self.path.open("wb")
        self._epoch_offset_s = time.time() - now_s  # read once; stamps follow now_s
        self._last_flush_s = now_s

    def write(self, packet: bytes, now_s: float) -> None:
        if self._file is None:
            return
        stamp_us = int((self._epoch_offset_s + now_s) * 1e6)
        self._file.write(struct.pack(">Q", stamp_us) + packet)
        self.maybe_flush(now_s)

    def maybe_flush(self, now_s: float) -> None:
        """Flush when the last flush is at least a second old."""
        if now_s - self._last_flush_s >= TLOG_FLUSH_S:
            self.flush(now_s)

    def flush(self, now_s: float) -> None:
        if self._file is not None:
            self._file.flush()
            self._last_flush_s = now_s

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


class _UdpShell(asyncio.DatagramProtocol):
    """Feed a sans-I/O core from one UDP socket; send its output; one timer."""

    def __init__(self, core_factory: Callable[[float], _Core], url: str,
                 on_events: Callable[[Event], None], tlog_path: str | Path | None) -> None:
        self.url = parse_udp_url(url)
        self._core_factory = core_factory
        self._on_event = on_events
        self._tlog_path = tlog_path
        self.core: _Core | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._transport: asyncio.DatagramTransport | None = None
        self._timer: asyncio.TimerHandle | None = None
        self._tlog: TlogWriter | None = None
        self._last_sender: Addr | None = None
        self._remote: Addr | None = ((self.url.host, self.url.port)
                                     if self.url.mode == "udpout" else None)
        self.datagrams_sent = 0
        self.datagrams_unsent = 0  # nobody to send to yet (udpin before any peer)
        self.send_errors = 0
        self.closed = False

    async def open(self) -> None:
        if self._transport is not None:
            return
        if self.closed:
            raise LinkError("CLOSED", "open()")
        loop = asyncio.get_running_loop()
        self._loop = loop
        if self.url.mode == "udpin":
            local = (self.url.host, self.url.port)
        else:  # an ephemeral port on the interface that reaches the remote
            local = ("127.0.0.1" if self.url.host.startswith("127.") else "0.0.0.0", 0)
        try:
            await loop.create_datagram_endpoint(lambda: self, local_addr=local)
        except OSError as exc:
            raise LinkError("BIND_ERROR", "open()", f"{self.url}: {exc}") from exc
        self.core = self._core_factory(loop.time())
        if self._tlog_path is not None:
            self._tlog = TlogWriter(self._tlog_path, loop.time())
        self.service()

    @property
    def local_address(self) -> tuple[str, int]:
        if self._transport is None:
            raise LinkError("CLOSED", "local_address", "the socket is not open")
        host, port = self._transport.get_extra_info("sockname")[:2]
        return str(host), int(port)

    def now(self) -> float:
        if self._loop is None:
            raise LinkError("CLOSED", "now()", "the socket is not open")
        return self._loop.time()

    # asyncio.DatagramProtocol
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        # CPython 3.11's selector datagram transport does not subclass DatagramTransport
        self._transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: Any) -> None:
        if self.core is None or self.closed:
            return
        now = self.now()
        self._last_sender = addr
        if self._tlog is not None:
            self._tlog.write(data, now)
        self.core.receive_datagram(data, addr, now)
        self.service()

    def error_received(self, exc: Exception) -> None:
        self.send_errors += 1  # e.g. ICMP port unreachable while the peer is not up yet

    def connection_lost(self, exc: Exception | None) -> None:
        self._transport = None

    def service(self) -> float:
        """Send what the core has, hand its events over, re-arm the timer; returns now."""
        now = self.now()
        if self.core is None or self.closed:
            return now
        for data, addr in self.core.datagrams_to_send(now):
            dest = addr or self._remote or self._last_sender
            if dest is None or self._transport is None:
                self.datagrams_unsent += 1
                continue
            self._transport.sendto(data, dest)
            self.datagrams_sent += 1
            if self._tlog is not None:
                self._tlog.write(data, now)
        while (event := self.core.next_event()) is not None:
            self._on_event(event)
        if self._tlog is not None:
            self._tlog.maybe_flush(now)
        if self._timer is not None:
            self._timer.cancel()
        assert self._loop is not None
        self._timer = self._loop.call_at(max(self.core.get_timer(), now + 1e-3), self.service)
        return now

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        if self._transport is not None:
            self._transport.close()
        if self._tlog is not None:
            self._tlog.close()
        close_core = getattr(self.core, "close", None)
        if close_core is not None:
            close_core()  # persists the signing timestamp


class PymavlinkVehicleLink:
    """:class:`companion.link.interface.VehicleLink` over :class:`MavlinkSession`."""

    backend = "pymavlink"

    def __init__(self, url: str, *, system_id: int = DEFAULT_SYSTEM_ID,
                 component_id: int = COMPANION_COMPONENT_ID,
                 vehicle_system_id: int | None = None, expected_autopilot: str | None = None,
                 tlog_path: str | Path | None = None, telemetry_rate_hz: float | None = None,
                 ardupilot_hold_mode: str = "LOITER", signer: Signer | None = None) -> None:
        """``telemetry_rate_hz`` asks the vehicle for LOCAL_POSITION_NED at that rate
        (MAV_CMD_SET_MESSAGE_INTERVAL) on connect; ``ardupilot_hold_mode`` is LOITER or
        BRAKE (docs/spec/mavlink-notes.md "Modes"); ``signer`` signs the link and requires signed
        vehicle traffic (:mod:`companion.mavlink.signing`)."""
        if ardupilot_hold_mode not in ("LOITER", "BRAKE"):
            raise ValueError("ardupilot_hold_mode must be LOITER or BRAKE")
        self._shell = _UdpShell(
            lambda now: MavlinkSession(now_s=now, system_id=system_id,
                                       component_id=component_id,
                                       vehicle_system_id=vehicle_system_id, signer=signer),
            url, self._on_event, tlog_path)
        self._signed = signer is not None
        self._expected_autopilot = expected_autopilot
        self._telemetry_rate_hz = telemetry_rate_hz
        self._ardupilot_hold = ardupilot_hold_mode
        self._pulse = Pulse()
        self._replies: dict[int, asyncio.Future[Event]] = {}
        self._telemetry_seq = 0

    # ------------------------------------------------------------------ plumbing

    @property
    def session(self) -> MavlinkSession:
        core = self._shell.core
        if not isinstance(core, MavlinkSession):
            raise LinkError("CLOSED", "session", "call connect() or open() first")
        return core

    @property
    def local_address(self) -> tuple[str, int]:
        """The bound socket address (read the port back after ``udpin://...:0``)."""
        return self._shell.local_address

    async def open(self) -> None:
        """Bind the socket (connect() does this too)."""
        await self._shell.open()

    def _on_event(self, event: Event) -> None:
        if isinstance(event, CommandAcked | CommandTimedOut):
            fut = self._replies.pop(event.command_id, None)
        elif isinstance(event, ParamSetResolved | ParamSetTimedOut):
            fut = self._replies.pop(event.request_id, None)
        else:
            fut = None
        if fut is not None and not fut.done():
            fut.set_result(event)
        if isinstance(event, VehicleTelemetryUpdated):
            self._telemetry_seq += 1
        self._pulse.fire()

    async def _reply(self, request_id: int, timeout_s: float, origin: str) -> Event:
        fut: asyncio.Future[Event] = asyncio.get_running_loop().create_future()
        self._replies[request_id] = fut
        self._shell.service()
        try:
            async with asyncio.timeout(max(0.0, timeout_s)):
                return await fut
        except TimeoutError:
            raise LinkTimeout(origin, "no answer from the vehicle") from None
        finally:
            self._replies.pop(request_id, None)

    async def _command(self, send: Callable[[float], int], origin: str,
                       timeout_s: float) -> None:
        """Send a COMMAND_LONG (the session retries it) and require ACCEPTED."""
        try:
            command_id = send(self._shell.now())
        except SessionError as exc:
            raise LinkError("NO_SYSTEM", origin, str(exc)) from exc
        reply = await self._reply(command_id, timeout_s, origin)
        if isinstance(reply, CommandTimedOut):
            raise LinkTimeout(origin, f"no COMMAND_ACK after {reply.attempts} tries"
                              if reply.reason == "no_ack" else "superseded by a newer command")
        assert isinstance(reply, CommandAcked)
        if reply.result != mavlink2.MAV_RESULT_ACCEPTED:
            raise LinkError(reply.result_name, origin, f"MAV_CMD {reply.command}")

    async def _set_mode(self, mode: str, want: str, origin: str, timeout_s: float) -> None:
        deadline = self._shell.now() + timeout_s
        if self.session.mode == want:
            return
        await self._command(lambda now: self.session.set_mode(mode, now_s=now), origin,
                            timeout_s)
        await self._pulse.wait_until(lambda: self.session.mode == want,
                                     deadline - self._shell.now(), origin,
                                     f"heartbeat with mode {want}")

    # ------------------------------------------------------------------ VehicleLink

    async def connect(self, timeout_s: float) -> None:
        """Bind, wait for the vehicle's heartbeat, then (best effort, at most
        ``CONNECT_SETTLE_S``) for its first position and landed state, so that
        ``status`` and ``latest_telemetry()`` are complete when this returns."""
        await self._shell.open()
        deadline = self._shell.now() + timeout_s
        try:
            await self._pulse.wait_until(lambda: self.session.connected, timeout_s,
                                         "connect()", f"vehicle heartbeat on {self._shell.url}")
        except LinkTimeout as exc:
            if not self._signed:
                raise
            raise LinkTimeout("connect()", self.unauthenticated_summary(timeout_s)) from exc
        session = self.session
        with contextlib.suppress(LinkTimeout):
            await self._pulse.wait_until(
                lambda: session.telemetry is not None and session.landed_state is not None,
                min(CONNECT_SETTLE_S, deadline - self._shell.now()), "connect()", "state")
        autopilot = self.session.autopilot
        if self._expected_autopilot is not None and autopilot != self._expected_autopilot:
            raise LinkError("AUTOPILOT_MISMATCH", "connect()",
                            f"expected {self._expected_autopilot}, the vehicle is {autopilot}")
        if self._telemetry_rate_hz is not None:
            now = self._shell.now()
            for msg_id in (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                           mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE):
                self.session.request_message_interval(msg_id, self._telemetry_rate_hz,
                                                      now_s=now)
            self._shell.service()

    @property
    def status(self) -> VehicleStatus:
        if not isinstance(self._shell.core, MavlinkSession) or self._shell.closed:
            return VehicleStatus(False, False, None, None, None, None)
        s = self.session.status(self._shell.now())
        landed = None if s.landed_state in (None, "undefined") else s.landed_state == "on_ground"
        return VehicleStatus(s.connected, s.armed, s.mode, landed, s.autopilot,
                             s.since_heartbeat_s, s.mode_raw, s.landed_state, s.system_id,
                             self.session.link_rtt_s, self.session.link_loss)

    def latest_telemetry(self) -> VehicleTelemetry | None:
        core = self._shell.core
        return core.telemetry if isinstance(core, MavlinkSession) else None

    async def wait_telemetry(self, timeout_s: float) -> VehicleTelemetry:
        seq = self._telemetry_seq
        await self._pulse.wait_until(lambda: self._telemetry_seq != seq, timeout_s,
                                     "wait_telemetry()", "LOCAL_POSITION_NED")
        telemetry = self.session.telemetry
        assert telemetry is not None
        return telemetry

    async def arm(self, timeout_s: float) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM p1 = 1, then a heartbeat with SAFETY_ARMED."""
        deadline = self._shell.now() + timeout_s
        if self.session.armed:
            return
        await self._command(lambda now: self.session.arm(now_s=now), "arm()", timeout_s)
        await self._pulse.wait_until(lambda: self.session.armed, deadline - self._shell.now(),
                                     "arm()", "armed heartbeat")

    async def disarm(self, timeout_s: float) -> None:
        deadline = self._shell.now() + timeout_s
        await self._command(lambda now: self.session.disarm(now_s=now), "disarm()", timeout_s)
        await self._pulse.wait_until(lambda: not self.session.armed,
                                     deadline - self._shell.now(), "disarm()",
                                     "disarmed heartbeat")

    async def takeoff(self, alt_m: float, timeout_s: float) -> None:
        """Take off to ``alt_m`` above the current position (docs/spec/mavlink-notes.md "Modes").

        PX4: PARAM_SET MIS_TAKEOFF_ALT and its PARAM_VALUE echo, arm if needed,
        MAV_CMD_NAV_TAKEOFF. ArduPilot: GUIDED, arm, NAV_TAKEOFF with p7 = altitude.
        Returns when LOCAL_POSITION_NED is within ``takeoff_tolerance_m`` of it and the
        climb has ended.
        """
        if not (math.isfinite(alt_m) and alt_m > 0.0):
            raise ValueError(f"take-off altitude must be positive, got {alt_m}")
        deadline = self._shell.now() + timeout_s

        def left() -> float:
            return deadline - self._shell.now()

        start = self.latest_telemetry() or await self.wait_telemetry(left())
        ground_down_m = float(start.p_ned_m[2])
        session = self.session
        if session.autopilot == "px4":
            rid = session.set_param("MIS_TAKEOFF_ALT", alt_m, now_s=self._shell.now())
            reply = await self._reply(rid, left(), "takeoff()")
            if isinstance(reply, ParamSetTimedOut):
                raise LinkTimeout("takeoff()", "no PARAM_VALUE echo of MIS_TAKEOFF_ALT")
            assert isinstance(reply, ParamSetResolved)
            if abs(reply.value - alt_m) > 1e-3 * max(1.0, alt_m):
                raise LinkError("PARAM_REJECTED", "takeoff()",
                                f"MIS_TAKEOFF_ALT is {reply.value}, wanted {alt_m}")
        else:
            await self._set_mode("GUIDED", "offboard", "takeoff()", left())
        await self.arm(left())
        await self._command(lambda now: session.takeoff(alt_m, now_s=now), "takeoff()",
                            left())
        goal = alt_m - takeoff_tolerance_m(alt_m)

        def high_enough() -> bool:
            t = session.telemetry
            return (t is not None and ground_down_m - float(t.p_ned_m[2]) >= goal
                    and abs(float(t.v_ned_m_s[2])) <= TAKEOFF_SETTLED_M_S)

        await self._pulse.wait_until(high_enough, left(), "takeoff()",
                                     f"altitude {alt_m:.1f} m")

    def send_velocity_ned(self, v_ned_m_s: Sequence[float] | np.ndarray,
                          yaw_rad: float | None = None) -> float:
        """SET_POSITION_TARGET_LOCAL_NED now; returns the loop time it was sent at."""
        try:
            self.session.send_velocity_ned(v_ned_m_s, yaw_rad, now_s=self._shell.now())
        except SessionError as exc:
            raise LinkError("NO_SYSTEM", "send_velocity_ned()", str(exc)) from exc
        return self._shell.service()

    async def start_offboard(self, timeout_s: float) -> None:
        """PX4 OFFBOARD / ArduPilot GUIDED; setpoints must already be streaming."""
        last = self.session.last_setpoint_s
        if last is None or self._shell.now() - last > SETPOINT_FRESH_S:
            raise LinkError("NO_SETPOINT_SET", "start_offboard()",
                            "stream velocity setpoints before starting offboard")
        await self._set_mode("offboard", "offboard", "start_offboard()", timeout_s)

    async def hold(self, timeout_s: float) -> None:
        """PX4 AUTO.LOITER, ArduPilot LOITER (or BRAKE, see the constructor)."""
        mode = self._ardupilot_hold if self.session.autopilot == "ardupilot" else "hold"
        await self._set_mode(mode, "hold", "hold()", timeout_s)

    async def land(self, timeout_s: float) -> None:
        """MAV_CMD_NAV_LAND; returns once the vehicle reports LAND (or is on the ground)."""
        deadline = self._shell.now() + timeout_s
        session = self.session
        if session.mode != "land":
            await self._command(lambda now: session.land(now_s=now), "land()", timeout_s)
        await self._pulse.wait_until(
            lambda: session.mode == "land" or session.landed_state == "on_ground",
            deadline - self._shell.now(), "land()", "heartbeat with mode land")

    async def rtl(self, timeout_s: float) -> None:
        await self._set_mode("rtl", "rtl", "rtl()", timeout_s)

    def statustext(self, text: str, severity: int = mavlink2.MAV_SEVERITY_INFO) -> None:
        self.session.send_statustext(text, severity, now_s=self._shell.now())
        self._shell.service()

    def unauthenticated_summary(self, timeout_s: float) -> str:
        """Why a signed link saw no vehicle: the signing rejections so far."""
        rejected = self.counters()["rejected"]
        assert isinstance(rejected, dict)
        return (f"no authenticated heartbeat on {self._shell.url} within {timeout_s:.1f} s: "
                f"{rejected['unsigned']} unsigned / {rejected['bad_signature']} badly signed"
                f" / {rejected['replayed']} replayed packets")

    def counters(self) -> dict[str, object]:
        """docs/spec/cli.md counters; all zero before the socket was opened."""
        core = self._shell.core
        return core.counters() if isinstance(core, MavlinkSession) else LinkCounters().as_dict()

    async def close(self) -> None:
        self._shell.close()
        for fut in self._replies.values():
            if not fut.done():
                fut.cancel()
        self._replies.clear()
        self._pulse.fire()
        await asyncio.sleep(0)  # let the transport finish closing


class PymavlinkTargetSource:
    """:class:`companion.link.interface.TargetSource`: a :class:`TargetSession` on a socket."""

    def __init__(self, url: str, link: LinkSpec | None = None, *,
                 origin: GeodeticOrigin | Sequence[float] | None = None,
                 target_system_id: int | None = None, system_id: int = DEFAULT_SYSTEM_ID,
                 component_id: int = COMPANION_COMPONENT_ID,
                 tlog_path: str | Path | None = None, queue_size: int = 256,
                 signer: Signer | None = None, peer_system_ids: Sequence[int] = ()) -> None:
        """``origin`` and ``target_system_id`` default to those of ``link`` (a mission's
        ``link`` block); one of the two ways must give them. ``signer`` signs the link
        and requires signed target traffic; ``peer_system_ids``: the other vehicles
        whose positions arrive here (synchronous arrival, :meth:`peers`)."""
        if origin is None:
            origin = link.origin if link is not None else None
        if target_system_id is None:
            target_system_id = link.target_system_id if link is not None else None
        if origin is None or target_system_id is None:
            raise ValueError("give a LinkSpec or both origin and target_system_id")
        self._shell = _UdpShell(
            lambda now: TargetSession(origin=origin, target_system_id=target_system_id,
                                      now_s=now, system_id=system_id,
                                      component_id=component_id, signer=signer,
                                      peer_system_ids=peer_system_ids),
            url, self._on_event, tlog_path)
        self._pulse = Pulse()
        self._latest: TargetMeasurement | None = None
        self._seq = 0
        self._queues: list[asyncio.Queue[TargetMeasurement | None]] = []
        self._queue_size = queue_size

    @property
    def session(self) -> TargetSession:
        core = self._shell.core
        if not isinstance(core, TargetSession):
            raise LinkError("CLOSED", "session", "call open() first")
        return core

    @property
    def local_address(self) -> tuple[str, int]:
        return self._shell.local_address

    async def open(self) -> None:
        """Bind the socket; measurements are collected from then on."""
        await self._shell.open()

    start = open  # the name companion.daemon.run uses

    def _on_event(self, event: Event) -> None:
        if isinstance(event, TargetMeasured):
            self._latest = event.measurement
            self._seq += 1
            self._broadcast(event.measurement)
            self._pulse.fire()

    def _broadcast(self, item: TargetMeasurement | None) -> None:
        for q in self._queues:
            if q.full():  # a slow consumer loses the oldest, never blocks us
                q.get_nowait()
            q.put_nowait(item)

    def latest_target(self) -> TargetMeasurement | None:
        return self._latest

    def peers(self) -> dict[int, TargetMeasurement]:
        """The latest state of each peer vehicle, by system id (arrival time included)."""
        core = self._shell.core
        return dict(core.peers) if isinstance(core, TargetSession) else {}

    async def wait_target(self, timeout_s: float) -> TargetMeasurement:
        """The next measurement after the call."""
        seq = self._seq
        await self._pulse.wait_until(lambda: self._seq != seq, timeout_s, "wait_target()",
                                     "target measurement")
        assert self._latest is not None
        return self._latest

    async def measurements(self) -> AsyncIterator[TargetMeasurement]:
        """Every measurement from now on (bounded queue, oldest dropped if slow).

        Ends when the source is closed. Waiting for the next item is not bounded
        here: bound it in the consumer (``asyncio.timeout`` around ``anext``).
        """
        q: asyncio.Queue[TargetMeasurement | None] = asyncio.Queue(self._queue_size)
        self._queues.append(q)
        try:
            while not self._shell.closed:
                item = await q.get()
                if item is None:
                    return
                yield item
        finally:
            with contextlib.suppress(ValueError):
                self._queues.remove(q)

    def counters(self) -> dict[str, object]:
        core = self._shell.core
        return core.counters() if isinstance(core, TargetSession) else LinkCounters().as_dict()

    async def close(self) -> None:
        self._shell.close()
        self._broadcast(None)
        self._pulse.fire()
        await asyncio.sleep(0)
