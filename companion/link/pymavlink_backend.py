"""The default vehicle link: :class:`~companion.mavlink.session.MavlinkSession` in an asyncio shell.

:class:`PymavlinkVehicleLink` implements :class:`companion.link.interface.VehicleLink`
on a :class:`~companion.link.udp_shell.UdpShell` (the socket, the timer and the URLs of
docs/spec/mavlink-notes.md "Identities and ports"); a ``tlog_path`` logs every datagram
(:mod:`companion.link.tlog`). It turns the session's events into awaited results:
command and parameter replies resolve futures, state changes wake the waits of
:class:`~companion.link.interface.Pulse`, and every wait is bounded by its timeout.

The same shell carries :class:`~companion.mavlink.target_session.TargetSession` on a second
socket: :class:`~companion.link.target_source.PymavlinkTargetSource`, which both backends
use for the target (importable from here too, as :class:`TlogWriter` is).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.link.interface import (
    LinkError,
    LinkTimeout,
    Pulse,
    VehicleStatus,
    takeoff_tolerance_m,
)
from companion.link.target_source import PymavlinkTargetSource
from companion.link.tlog import TLOG_FLUSH_S, TlogWriter
from companion.link.udp_shell import UdpShell
from companion.mavlink.events import (
    CommandAcked,
    CommandTimedOut,
    Event,
    LinkCounters,
    ParamSetResolved,
    ParamSetTimedOut,
    VehicleTelemetry,
    VehicleTelemetryUpdated,
)
from companion.mavlink.protocol import COMPANION_COMPONENT_ID, DEFAULT_SYSTEM_ID, SessionError
from companion.mavlink.session import MavlinkSession
from companion.mavlink.signing import Signer

# PymavlinkTargetSource, TlogWriter and TLOG_FLUSH_S lived here: still importable
__all__ = ["CONNECT_SETTLE_S", "SETPOINT_FRESH_S", "TAKEOFF_SETTLED_M_S", "TLOG_FLUSH_S",
           "PymavlinkTargetSource", "PymavlinkVehicleLink", "TlogWriter"]

SETPOINT_FRESH_S = 1.0  # start_offboard needs a setpoint at most this old
TAKEOFF_SETTLED_M_S = 0.1  # take-off done: near the altitude and no longer climbing
CONNECT_SETTLE_S = 2.0  # connect() waits this long at most for position and landed state


class PymavlinkVehicleLink:
    """:class:`companion.link.interface.VehicleLink` over :class:`MavlinkSession`."""

    backend = "pymavlink"

    def __init__(self, url: str, *, system_id: int = DEFAULT_SYSTEM_ID,
                 component_id: int = COMPANION_COMPONENT_ID,
                 vehicle_system_id: int | None = None, expected_autopilot: str | None = None,
                 tlog_path: str | Path | None = None, telemetry_rate_hz: float | None = None,
                 ardupilot_hold_mode: str = "LOITER", signer: Signer | None = None,
                 tlog_max_bytes: int | None = None) -> None:
        """``telemetry_rate_hz`` asks the vehicle for LOCAL_POSITION_NED at that rate
        (MAV_CMD_SET_MESSAGE_INTERVAL) on connect; ``ardupilot_hold_mode`` is LOITER or
        BRAKE (docs/spec/mavlink-notes.md "Modes"); ``signer`` signs the link and requires signed
        vehicle traffic (:mod:`companion.mavlink.signing`); ``tlog_max_bytes`` bounds the
        tlog (default :data:`~companion.link.tlog.TLOG_MAX_BYTES`). A tlog that stops
        (write error, size bound, free-space floor) is said once by STATUSTEXT
        (warning) and counted (``tlog_errors``, ``tlog_dropped``); the flight goes on."""
        if ardupilot_hold_mode not in ("LOITER", "BRAKE"):
            raise ValueError("ardupilot_hold_mode must be LOITER or BRAKE")
        self._shell = UdpShell(
            lambda now: MavlinkSession(now_s=now, system_id=system_id,
                                       component_id=component_id,
                                       vehicle_system_id=vehicle_system_id, signer=signer),
            url, self._on_event, tlog_path, tlog_max_bytes=tlog_max_bytes,
            on_tlog_stopped=self._tlog_stopped)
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

    def _tlog_stopped(self, why: str) -> None:
        core = self._shell.core
        if isinstance(core, MavlinkSession) and core.vehicle_system is not None:
            core.send_statustext(f"parnav: tlog stopped: {why}"[:50],
                                 mavlink2.MAV_SEVERITY_WARNING, now_s=self._shell.now())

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

    async def _set_mode(self, mode: str, want: str, origin: str, timeout_s: float,
                        always: bool = False) -> None:
        """Ask for ``mode`` and wait for a heartbeat in it. Skipped when the session's
        (confirmed) mode already is ``want``, unless ``always``: the hold, land and RTL
        of a failsafe or a stop are always sent (DO_SET_MODE is idempotent)."""
        deadline = self._shell.now() + timeout_s
        if self.session.mode == want and not always:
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
        await self._set_mode(mode, "hold", "hold()", timeout_s, always=True)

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
        out = core.counters() if isinstance(core, MavlinkSession) else LinkCounters().as_dict()
        out.update(self._shell.counters())  # tlog_errors, tlog_dropped
        return out

    async def close(self) -> None:
        self._shell.close()
        for fut in self._replies.values():
            if not fut.done():
                fut.cancel()
        self._replies.clear()
        self._pulse.fire()
        await asyncio.sleep(0)  # let the transport finish closing

