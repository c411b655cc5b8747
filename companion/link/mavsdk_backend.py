"""The MAVSDK 4 backend of :class:`companion.link.interface.VehicleLink`.

MAVSDK 4 (the ``mavsdk`` 4.1 package) is a C library with an asyncio layer in
``mavsdk.asyncio``; there is no ``mavsdk_server``. We connect with
``mavsdk.asyncio.Mavsdk`` (``add_any_connection(url)``, ``first_autopilot()``) as a
manual configuration: system id 245, component 191, always sending heartbeats
(docs/spec/mavlink-notes.md "Identities and ports").

Telemetry callbacks come from MAVSDK's own thread. They are bridged as
docs/spec/style-anchors.md §1 asks, with one change: the asyncio layer's subscriptions use an
unbounded ``asyncio.Queue``; here each stream has a latest-only slot of capacity one
(:class:`_Latest`), filled from the callback thread and handed to the loop with
``call_soon_threadsafe``, so a slow loop sees the newest sample and memory cannot
grow. The blocking plugin calls (arm, take-off, mode changes) run on a small
executor of this link, under ``asyncio.timeout``; ``set_velocity_ned`` is a
non-blocking C call (a few microseconds), made on the loop thread.

Behaviour that differs from the pymavlink backend (docs/spec/mavlink-notes.md):

* MAVSDK always sends velocity setpoints with an absolute yaw (type_mask 2503). When
  the caller gives no yaw, the vehicle's current yaw (ATTITUDE) is sent, so it keeps
  its heading. After ``offboard.start()`` MAVSDK repeats the last setpoint at about
  20 Hz by itself, and stops when the vehicle leaves OFFBOARD / GUIDED.
* On ArduPilot, offboard start is GUIDED and MAVSDK's stop and ``hold()`` send BRAKE;
  MAVSDK reports LOITER and BRAKE both as HOLD (``mode_raw`` is MAVSDK's
  ``FlightMode`` name, so LOITER and BRAKE cannot be told apart here).
* ``status.since_heartbeat_s`` comes from HEARTBEATs seen through the MavlinkDirect
  plugin; ``connected`` is MAVSDK's own connection state (3 s heartbeat timeout).
* Counters: ``received`` counts every message MAVSDK delivered from the vehicle
  (MavlinkDirect, all messages); ``invalid_values`` counts non-finite telemetry
  samples dropped here. MAVSDK drops malformed packets (bad CRC, truncated, unknown)
  silently and has no signing counters, and it filters other systems out before we
  see them: ``malformed``, ``unsigned``, ``bad_signature``, ``replayed`` and ``gated``
  are not available and stay 0 (:data:`UNAVAILABLE_COUNTERS`).
* No tlog (MAVSDK owns the socket).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Generic, TypeVar

import numpy as np
from mavsdk.asyncio import Autopilot, Configuration, Mavsdk, MavsdkConnectionError
from mavsdk.exceptions import MavsdkError
from mavsdk.logging import LogLevel, log_subscribe
from mavsdk.plugins.action import Action
from mavsdk.plugins.mavlink_direct import MavlinkDirect
from mavsdk.plugins.offboard import Offboard, VelocityNedYaw
from mavsdk.plugins.server_utility import ServerUtility, StatusTextType
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry

from companion.link.interface import (
    LinkError,
    LinkTimeout,
    Pulse,
    VehicleStatus,
    parse_udp_url,
    takeoff_tolerance_m,
)
from companion.mavlink.events import LinkCounters, VehicleTelemetry
from companion.mavlink.protocol import (
    COMPANION_COMPONENT_ID,
    DEFAULT_SYSTEM_ID,
    HEARTBEAT_TIMEOUT_S,
)

log = logging.getLogger("parnav.mavsdk")

UNAVAILABLE_COUNTERS = ("malformed", "unsigned", "bad_signature", "replayed", "gated")
SETPOINT_FRESH_S = 1.0
CONNECT_SETTLE_S = 2.0  # connect() waits this long at most for position and landed state
TAKEOFF_SETTLED_M_S = 0.1  # take-off done: near the altitude and no longer climbing

_MODES = {FlightMode.OFFBOARD: "offboard", FlightMode.HOLD: "hold",
          FlightMode.TAKEOFF: "takeoff", FlightMode.LAND: "land",
          FlightMode.RETURN_TO_LAUNCH: "rtl", FlightMode.UNKNOWN: "unknown"}
_LANDED = {LandedState.ON_GROUND: "on_ground", LandedState.IN_AIR: "in_air",
           LandedState.TAKING_OFF: "takeoff", LandedState.LANDING: "landing",
           LandedState.UNKNOWN: "undefined"}
_AUTOPILOTS = {Autopilot.PX4: "px4", Autopilot.ARDUPILOT: "ardupilot"}
_SEVERITY = {0: StatusTextType.EMERGENCY, 1: StatusTextType.ALERT, 2: StatusTextType.CRITICAL,
             3: StatusTextType.ERROR, 4: StatusTextType.WARNING, 5: StatusTextType.NOTICE,
             6: StatusTextType.INFO, 7: StatusTextType.DEBUG}
_LOG_LEVELS = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.INFO,
               LogLevel.WARN: logging.WARNING, LogLevel.ERROR: logging.ERROR}
_log_bridge_lock = threading.Lock()
_log_bridged = False

T = TypeVar("T")


def _bridge_mavsdk_logs() -> None:
    """Send MAVSDK's console log (stderr, coloured) to Python logging instead."""
    global _log_bridged
    with _log_bridge_lock:
        if _log_bridged:
            return

        def handler(level: LogLevel, message: str, file: str | None, line: int) -> bool:
            log.log(_LOG_LEVELS.get(level, logging.INFO), "%s", message)
            return True  # suppress MAVSDK's own printing

        log_subscribe(handler)
        _log_bridged = True


class _Latest(Generic[T]):
    """A latest-only slot from MAVSDK's callback thread to the event loop.

    ``put`` (any thread) overwrites the slot and schedules one delivery with
    ``call_soon_threadsafe`` unless one is pending; ``deliver`` runs on the loop with
    the newest item. Items overwritten before delivery are counted in ``superseded``.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, deliver: Callable[[T, float], None],
                 ) -> None:
        self._loop = loop
        self._deliver_fn = deliver
        self._lock = threading.Lock()
        self._item: tuple[T, float] | None = None
        self._scheduled = False
        self.superseded = 0

    def put(self, item: T) -> None:
        arrival_s = self._loop.time()  # the monotonic clock, read in the callback thread
        with self._lock:
            if self._item is not None:
                self.superseded += 1
            self._item = (item, arrival_s)
            if self._scheduled:
                return
            self._scheduled = True
        with contextlib.suppress(RuntimeError):  # the loop is closed: nobody listens
            self._loop.call_soon_threadsafe(self._deliver)

    def _deliver(self) -> None:
        with self._lock:
            entry, self._item, self._scheduled = self._item, None, False
        if entry is not None:
            self._deliver_fn(*entry)


class MavsdkVehicleLink:
    """:class:`companion.link.interface.VehicleLink` over MAVSDK 4 (see the module doc)."""

    backend = "mavsdk"
    unavailable_counters = UNAVAILABLE_COUNTERS

    def __init__(self, url: str, *, system_id: int = DEFAULT_SYSTEM_ID,
                 component_id: int = COMPANION_COMPONENT_ID,
                 expected_autopilot: str | None = None) -> None:
        parse_udp_url(url)  # the same URL rules as the pymavlink backend
        self.url = url
        self._system_id = system_id
        self._component_id = component_id
        self._expected_autopilot = expected_autopilot
        self._loop: asyncio.AbstractEventLoop | None = None
        self._mavsdk: Mavsdk | None = None
        self._executor: ThreadPoolExecutor | None = None
        self._inflight: set[asyncio.Future[Any]] = set()
        self._subs: list[Callable[[], None]] = []
        self._pulse = Pulse()
        self._telemetry: Telemetry | None = None
        self._action: Action | None = None
        self._offboard: Offboard | None = None
        self._utility: ServerUtility | None = None
        self._closed = False
        # state, written on the loop thread only (except the two counters below)
        self.autopilot: str | None = None
        self.vehicle_system: int | None = None
        self._connected = False
        self._mode: str | None = None
        self._mode_raw: str | None = None
        self._armed = False
        self._landed_state: str | None = None
        self._latest: VehicleTelemetry | None = None
        self._telemetry_seq = 0
        self._yaw_rad: float | None = None
        self._last_setpoint_s: float | None = None
        self._offboard_started = False
        self._invalid_values = 0
        # written by MAVSDK's callback thread (plain ints / floats under the GIL)
        self._received = 0
        self._last_heartbeat_s: float | None = None

    # ------------------------------------------------------------------ plumbing

    def _now(self) -> float:
        if self._loop is None:
            raise LinkError("CLOSED", "now()", "call connect() first")
        return self._loop.time()

    async def _blocking(self, fn: Callable[[], Any], origin: str, timeout_s: float) -> Any:
        """Run a blocking MAVSDK call on our executor; map its error to LinkError."""
        if self._closed or self._executor is None or self._loop is None:
            raise LinkError("CLOSED", origin)
        fut = self._loop.run_in_executor(self._executor, fn)
        self._inflight.add(fut)
        fut.add_done_callback(self._inflight.discard)
        try:
            async with asyncio.timeout(max(0.0, timeout_s)):
                return await asyncio.shield(fut)
        except TimeoutError:
            raise LinkTimeout(origin, "MAVSDK did not return in time") from None
        except MavsdkError as exc:
            result = getattr(exc, "result", None)
            name = getattr(result, "name", None) or type(exc).__name__
            raise LinkError(str(name), origin, str(exc)) from exc

    def _require(self, plugin: T | None, origin: str) -> T:
        if plugin is None or self._closed:
            raise LinkError("CLOSED", origin, "not connected")
        return plugin

    # ------------------------------------------------------------------ callbacks (loop)

    def _on_position_velocity(self, pv: Any, arrival_s: float) -> None:
        p = np.array([pv.position.north_m, pv.position.east_m, pv.position.down_m], float)
        v = np.array([pv.velocity.north_m_s, pv.velocity.east_m_s, pv.velocity.down_m_s], float)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
            self._invalid_values += 1
            return
        self._latest = VehicleTelemetry(arrival_s, p, v, None)
        self._telemetry_seq += 1
        self._pulse.fire()

    def _on_flight_mode(self, mode: FlightMode, arrival_s: float) -> None:
        self._mode = _MODES.get(mode, mode.name)
        self._mode_raw = mode.name
        self._pulse.fire()

    def _on_armed(self, armed: bool, arrival_s: float) -> None:
        self._armed = bool(armed)
        self._pulse.fire()

    def _on_landed(self, state: LandedState, arrival_s: float) -> None:
        self._landed_state = _LANDED.get(state, "undefined")
        self._pulse.fire()

    def _on_attitude(self, euler: Any, arrival_s: float) -> None:
        if math.isfinite(euler.yaw_deg):
            self._yaw_rad = math.radians(euler.yaw_deg)

    def _on_connected(self, connected: bool, arrival_s: float) -> None:
        self._connected = bool(connected)
        self._pulse.fire()

    def _on_any_message(self, msg: Any, _user_data: Any = None) -> None:  # MAVSDK thread
        self._received += 1
        if msg.message_name == "HEARTBEAT" and msg.component_id == 1:
            self._last_heartbeat_s = self._loop.time() if self._loop is not None else None

    # ------------------------------------------------------------------ VehicleLink

    async def connect(self, timeout_s: float) -> None:
        """Add the connection and wait for the first autopilot and its first heartbeat."""
        if self._closed:
            raise LinkError("CLOSED", "connect()")
        loop = asyncio.get_running_loop()
        self._loop = loop
        deadline = loop.time() + timeout_s
        _bridge_mavsdk_logs()
        self._executor = ThreadPoolExecutor(max_workers=2, thread_name_prefix="parnav-mavsdk")
        self._mavsdk = Mavsdk(Configuration.create_manual(
            self._system_id, self._component_id, True))
        try:
            async with asyncio.timeout(max(0.0, timeout_s)):
                await self._mavsdk.add_any_connection(self.url)
        except MavsdkConnectionError as exc:
            raise LinkError("CONNECTION_ERROR", "connect()", str(exc)) from exc
        except TimeoutError:
            raise LinkTimeout("connect()", "add_any_connection") from None
        try:
            async with asyncio.timeout(max(0.0, deadline - loop.time()) + 1.0):
                system = await self._mavsdk.first_autopilot(
                    timeout_s=max(0.0, deadline - loop.time()))
        except TimeoutError:
            system = None
        if system is None:
            raise LinkTimeout("connect()", f"no autopilot on {self.url}")
        if self._last_heartbeat_s is None:  # discovery is a heartbeat, just heard
            self._last_heartbeat_s = loop.time()
        self.vehicle_system = await system.get_system_id()
        self.autopilot = _AUTOPILOTS.get(await system.autopilot_type(), "generic")
        if self._expected_autopilot is not None and self.autopilot != self._expected_autopilot:
            raise LinkError("AUTOPILOT_MISMATCH", "connect()",
                            f"expected {self._expected_autopilot}, the vehicle is "
                            f"{self.autopilot}")
        self._subscribe(system._system)  # the raw System the plugins are built on
        self._connected = await system.is_connected()
        await self._pulse.wait_until(lambda: self._mode is not None, deadline - loop.time(),
                               "connect()", "flight mode from the vehicle")
        with contextlib.suppress(LinkTimeout):  # best effort: a complete status on return
            await self._pulse.wait_until(
                lambda: self._latest is not None and self._landed_state is not None,
                min(CONNECT_SETTLE_S, deadline - loop.time()), "connect()", "state")

    def _subscribe(self, raw_system: Any) -> None:
        loop = self._loop
        assert loop is not None
        tel = self._telemetry = Telemetry(raw_system)
        self._action = Action(raw_system)
        self._offboard = Offboard(raw_system)
        self._utility = ServerUtility(raw_system)
        direct = MavlinkDirect(raw_system)
        self._direct = direct

        def bridge(subscribe: Callable[..., Any], unsubscribe: Callable[[Any], None],
                   deliver: Callable[[Any, float], None]) -> None:
            slot: _Latest[Any] = _Latest(loop, deliver)
            handle = subscribe(lambda data, _ud: slot.put(data))
            self._subs.append(lambda: unsubscribe(handle))

        bridge(tel.subscribe_position_velocity_ned, tel.unsubscribe_position_velocity_ned,
               self._on_position_velocity)
        bridge(tel.subscribe_flight_mode, tel.unsubscribe_flight_mode, self._on_flight_mode)
        bridge(tel.subscribe_armed, tel.unsubscribe_armed, self._on_armed)
        bridge(tel.subscribe_landed_state, tel.unsubscribe_landed_state, self._on_landed)
        bridge(tel.subscribe_attitude_euler, tel.unsubscribe_attitude_euler, self._on_attitude)
        bridge(raw_system.subscribe_is_connected, raw_system.unsubscribe_is_connected,
               self._on_connected)
        handle = direct.subscribe_message("", self._on_any_message)
        self._subs.append(lambda: direct.unsubscribe_message(handle))

    @property
    def status(self) -> VehicleStatus:
        if self._loop is None or self._closed:
            return VehicleStatus(False, False, None, None, None, None)
        since = None if self._last_heartbeat_s is None else self._now() - self._last_heartbeat_s
        connected = self._connected and (since is None or since < HEARTBEAT_TIMEOUT_S)
        state = self._landed_state
        landed = None if state in (None, "undefined") else state == "on_ground"
        return VehicleStatus(connected, self._armed, self._mode, landed, self.autopilot, since,
                             self._mode_raw, state, self.vehicle_system)

    def latest_telemetry(self) -> VehicleTelemetry | None:
        return self._latest

    async def wait_telemetry(self, timeout_s: float) -> VehicleTelemetry:
        seq = self._telemetry_seq
        await self._pulse.wait_until(lambda: self._telemetry_seq != seq, timeout_s,
                               "wait_telemetry()", "position_velocity_ned")
        assert self._latest is not None
        return self._latest

    async def arm(self, timeout_s: float) -> None:
        action = self._require(self._action, "arm()")
        deadline = self._now() + timeout_s
        if self._armed:
            return
        await self._blocking(action.arm, "arm()", timeout_s)
        await self._pulse.wait_until(lambda: self._armed, deadline - self._now(), "arm()",
                               "armed state")

    async def disarm(self, timeout_s: float) -> None:
        action = self._require(self._action, "disarm()")
        deadline = self._now() + timeout_s
        await self._blocking(action.disarm, "disarm()", timeout_s)
        await self._pulse.wait_until(lambda: not self._armed, deadline - self._now(), "disarm()",
                               "disarmed state")

    async def takeoff(self, alt_m: float, timeout_s: float) -> None:
        """``set_takeoff_altitude`` (PX4: PARAM_SET MIS_TAKEOFF_ALT), arm, ``takeoff``;
        returns near the altitude above the current position."""
        if not (math.isfinite(alt_m) and alt_m > 0.0):
            raise ValueError(f"take-off altitude must be positive, got {alt_m}")
        action = self._require(self._action, "takeoff()")
        deadline = self._now() + timeout_s

        def left() -> float:
            return deadline - self._now()

        start = self._latest or await self.wait_telemetry(left())
        ground_down_m = float(start.p_ned_m[2])
        await self._blocking(lambda: action.set_takeoff_altitude(float(alt_m)), "takeoff()",
                             left())
        await self.arm(left())
        await self._blocking(action.takeoff, "takeoff()", left())
        goal = alt_m - takeoff_tolerance_m(alt_m)

        def high_enough() -> bool:
            t = self._latest
            return (t is not None and ground_down_m - float(t.p_ned_m[2]) >= goal
                    and abs(float(t.v_ned_m_s[2])) <= TAKEOFF_SETTLED_M_S)

        await self._pulse.wait_until(high_enough, left(), "takeoff()", f"altitude {alt_m:.1f} m")

    def send_velocity_ned(self, v_ned_m_s: Sequence[float] | np.ndarray,
                          yaw_rad: float | None = None) -> float:
        """``offboard.set_velocity_ned`` now (mask 2503 on the wire; see the module doc)."""
        offboard = self._require(self._offboard, "send_velocity_ned()")
        v = np.asarray(v_ned_m_s, dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise ValueError(f"velocity setpoint must be 3 finite numbers, got {v_ned_m_s!r}")
        if yaw_rad is not None and not math.isfinite(yaw_rad):
            raise ValueError(f"yaw must be finite, got {yaw_rad}")
        yaw = yaw_rad if yaw_rad is not None else (self._yaw_rad or 0.0)
        try:
            offboard.set_velocity_ned(VelocityNedYaw(float(v[0]), float(v[1]), float(v[2]),
                                                     math.degrees(yaw)))
        except MavsdkError as exc:
            result = getattr(getattr(exc, "result", None), "name", "FAILED")
            raise LinkError(result, "send_velocity_ned()", str(exc)) from exc
        now = self._now()
        self._last_setpoint_s = now
        return now

    async def start_offboard(self, timeout_s: float) -> None:
        offboard = self._require(self._offboard, "start_offboard()")
        deadline = self._now() + timeout_s
        last = self._last_setpoint_s
        if last is None or self._now() - last > SETPOINT_FRESH_S:
            raise LinkError("NO_SETPOINT_SET", "start_offboard()",
                            "stream velocity setpoints before starting offboard")
        await self._blocking(offboard.start, "start_offboard()", timeout_s)
        self._offboard_started = True
        await self._pulse.wait_until(lambda: self._mode == "offboard", deadline - self._now(),
                               "start_offboard()", "flight mode offboard")

    async def hold(self, timeout_s: float) -> None:
        """``offboard.stop()`` after our offboard start (ends MAVSDK's 20 Hz stream; PX4
        LOITER / ArduPilot BRAKE), else ``action.hold()``."""
        deadline = self._now() + timeout_s
        if self._offboard_started:
            offboard = self._require(self._offboard, "hold()")
            await self._blocking(offboard.stop, "hold()", timeout_s)
            self._offboard_started = False
        elif self._mode != "hold":
            action = self._require(self._action, "hold()")
            await self._blocking(action.hold, "hold()", timeout_s)
        await self._pulse.wait_until(lambda: self._mode == "hold", deadline - self._now(), "hold()",
                               "flight mode hold")

    async def land(self, timeout_s: float) -> None:
        action = self._require(self._action, "land()")
        deadline = self._now() + timeout_s
        await self._blocking(action.land, "land()", timeout_s)
        self._offboard_started = False
        await self._pulse.wait_until(
            lambda: self._mode == "land" or self._landed_state == "on_ground",
            deadline - self._now(), "land()", "flight mode land")

    async def rtl(self, timeout_s: float) -> None:
        action = self._require(self._action, "rtl()")
        deadline = self._now() + timeout_s
        await self._blocking(action.return_to_launch, "rtl()", timeout_s)
        self._offboard_started = False
        await self._pulse.wait_until(lambda: self._mode == "rtl", deadline - self._now(), "rtl()",
                               "flight mode rtl")

    def statustext(self, text: str, severity: int = 6) -> None:
        """STATUSTEXT through MAVSDK's server-utility plugin."""
        utility = self._require(self._utility, "statustext()")
        if severity not in _SEVERITY:
            raise ValueError(f"MAV_SEVERITY is 0..7, got {severity}")
        try:
            utility.send_status_text(_SEVERITY[severity], text)
        except MavsdkError as exc:
            result = getattr(getattr(exc, "result", None), "name", "FAILED")
            raise LinkError(result, "statustext()", str(exc)) from exc

    def counters(self) -> dict[str, object]:
        c = LinkCounters(received=self._received)
        c.rejected["invalid_values"] = self._invalid_values
        return c.as_dict()

    async def close(self) -> None:
        """Wait (bounded) for blocking calls in flight, unsubscribe, destroy MAVSDK."""
        if self._closed:
            return
        self._closed = True
        if self._inflight:
            await asyncio.wait(set(self._inflight), timeout=5.0)
        for unsubscribe in self._subs:
            with contextlib.suppress(Exception):
                unsubscribe()
        self._subs.clear()
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)
        self._pulse.fire()
