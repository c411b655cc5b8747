"""The one small interface the daemon flies through, and its two backends.

:class:`VehicleLink` is what ``companion.daemon.run`` uses; ``companion.link.pymavlink_backend``
(default: :class:`~companion.mavlink.session.MavlinkSession` behind an asyncio datagram shell)
and ``companion.link.mavsdk_backend`` (MAVSDK 4, ``mavsdk.asyncio``) implement it.
:class:`TargetSource` is the target telemetry socket; it always is the pymavlink one.

Behaviour both backends share (docs/spec/mavlink-notes.md):

* ``start_offboard`` asks for PX4 OFFBOARD / ArduPilot GUIDED; the caller must stream
  setpoints before ("Offboard / guided velocity control": PX4 wants > 2 Hz for about
  1 s first). Calling it without a recent setpoint is a caller's mistake and raises
  ``LinkError(result="NO_SETPOINT_SET")`` at once, as MAVSDK does.
* ``hold`` is PX4 AUTO.LOITER, ArduPilot LOITER or BRAKE; every mode method returns
  once a heartbeat reports the new mode ("Heartbeat": changes are only visible with
  the next heartbeat) and raises :class:`LinkError` otherwise.
* ``takeoff`` returns when the vehicle is near the altitude (within
  ``max(0.5 m, 5 %)``) and has stopped climbing (|v_down| <= 0.1 m/s), or raises.
  Waiting for the climb to end matters on ArduPilot, which stays in GUIDED after a
  take-off: the first velocity setpoint would otherwise start from a vertical climb.
* Every wait is bounded by its ``timeout_s``; a timeout raises :class:`LinkTimeout`.
"""

from __future__ import annotations

import asyncio
import re
from collections.abc import AsyncIterator, Callable, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from companion.mavlink.events import TargetMeasurement, VehicleTelemetry

__all__ = [
    "BACKENDS",
    "LinkError",
    "LinkTimeout",
    "Pulse",
    "TargetSource",
    "UdpUrl",
    "VehicleLink",
    "VehicleStatus",
    "VehicleTelemetry",
    "parse_udp_url",
    "takeoff_tolerance_m",
]

BACKENDS = ("pymavlink", "mavsdk")
NORMALIZED_MODES = ("offboard", "hold", "takeoff", "land", "rtl")


class LinkError(Exception):
    """A link operation failed. ``result`` says why, ``origin`` which call failed.

    ``result`` is a short upper-case reason: a MAV_RESULT name of the COMMAND_ACK
    (``"DENIED"``, ``"TEMPORARILY_REJECTED"``, ``"UNSUPPORTED"``...), a MAVSDK result
    name (``"COMMAND_DENIED"``, ``"NO_SETPOINT_SET"``...), or one of ``"TIMEOUT"``,
    ``"NO_SYSTEM"``, ``"NO_SETPOINT_SET"``, ``"MODE_NOT_REACHED"``, ``"PARAM_REJECTED"``,
    ``"AUTOPILOT_MISMATCH"``, ``"CLOSED"``. Public attributes, unlike MAVSDK's
    examples that read ``error._result`` (docs/spec/style-anchors.md §5).
    """

    def __init__(self, result: str, origin: str, detail: str = "") -> None:
        Exception.__init__(self, result, origin, detail)
        self.result = result
        self.origin = origin
        self.detail = detail

    def __str__(self) -> str:
        tail = f": {self.detail}" if self.detail else ""
        return f"{self.origin} failed with {self.result}{tail}"

    def __reduce__(self) -> tuple[object, tuple[str, ...]]:
        return type(self), (self.result, self.origin, self.detail)


class LinkTimeout(LinkError, TimeoutError):
    """A bounded wait ran out (``result == "TIMEOUT"``); also a built-in TimeoutError,
    so ``except TimeoutError`` around a link call catches it."""

    def __init__(self, origin: str, detail: str = "") -> None:
        super().__init__("TIMEOUT", origin, detail)

    def __reduce__(self) -> tuple[object, tuple[str, ...]]:
        return type(self), (self.origin, self.detail)


@dataclass(frozen=True)
class VehicleStatus:
    """A snapshot of the vehicle as the link sees it.

    ``mode`` is normalized: ``offboard`` (PX4 OFFBOARD, ArduPilot GUIDED), ``hold``
    (PX4 AUTO.LOITER, ArduPilot LOITER / BRAKE), ``takeoff``, ``land``, ``rtl``, else the
    raw name; ``None`` before the first heartbeat. ``landed`` is ``None`` until the
    vehicle reported a landed state (EXTENDED_SYS_STATE).
    """

    connected: bool
    armed: bool
    mode: str | None
    landed: bool | None
    autopilot: str | None  # "px4" | "ardupilot" | "generic"
    since_heartbeat_s: float | None
    mode_raw: str | None = None
    landed_state: str | None = None  # on_ground | in_air | takeoff | landing | undefined
    system_id: int | None = None
    link_rtt_s: float | None = None  # measured round trip (TIMESYNC), None: not measured
    link_loss: float | None = None  # one-way loss implied by unanswered TIMESYNC requests


@runtime_checkable
class VehicleLink(Protocol):
    """What the daemon needs from a vehicle link. All times are the loop's monotonic clock."""

    backend: str

    async def connect(self, timeout_s: float) -> None:
        """Open the link and wait for the vehicle's heartbeat."""

    @property
    def status(self) -> VehicleStatus: ...

    def latest_telemetry(self) -> VehicleTelemetry | None: ...

    async def wait_telemetry(self, timeout_s: float) -> VehicleTelemetry:
        """The next sample newer than the one ``latest_telemetry()`` returned on entry."""

    async def arm(self, timeout_s: float) -> None: ...

    async def disarm(self, timeout_s: float) -> None: ...

    async def takeoff(self, alt_m: float, timeout_s: float) -> None: ...

    def send_velocity_ned(self, v_ned_m_s: Sequence[float] | np.ndarray,
                          yaw_rad: float | None = None) -> float:
        """Send one velocity setpoint now (non-blocking); returns the send time."""

    async def start_offboard(self, timeout_s: float) -> None: ...

    async def hold(self, timeout_s: float) -> None: ...

    async def land(self, timeout_s: float) -> None: ...

    async def rtl(self, timeout_s: float) -> None: ...

    def statustext(self, text: str, severity: int = 6) -> None: ...

    def counters(self) -> dict[str, object]:
        """``{"received": N, "rejected": {malformed, unsigned, bad_signature, replayed,
        invalid_values, gated}}`` (docs/spec/cli.md ``parnav run`` link object); the
        pymavlink links add ``implausible`` (own positions refused as impossible jumps,
        also in ``invalid_values``), ``tlog_errors`` and ``tlog_dropped`` (a tlog stopped
        by a write error, its size bound or the free-space floor)."""

    async def close(self) -> None: ...


@runtime_checkable
class TargetSource(Protocol):
    """Target telemetry on its own socket (docs/spec/mavlink-notes.md "Target telemetry")."""

    async def open(self) -> None: ...

    def latest_target(self) -> TargetMeasurement | None: ...

    def peers(self) -> dict[int, TargetMeasurement]: ...

    async def wait_target(self, timeout_s: float) -> TargetMeasurement: ...

    def measurements(self) -> AsyncIterator[TargetMeasurement]: ...

    def counters(self) -> dict[str, object]: ...

    async def close(self) -> None: ...


@dataclass(frozen=True)
class UdpUrl:
    """A MAVSDK-style UDP URL: ``udpin`` binds and listens, ``udpout`` sends first."""

    mode: str  # "udpin" | "udpout"
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.mode}://{self.host}:{self.port}"


_URL = re.compile(r"^(udpin|udpout)://([^:/\s]*):(\d{1,5})$")


def parse_udp_url(url: str) -> UdpUrl:
    """Parse ``udpin://HOST:PORT`` (empty host = 0.0.0.0, port 0 = any free port) or
    ``udpout://HOST:PORT``. Raises ValueError for anything else."""
    m = _URL.match(url.strip()) if isinstance(url, str) else None
    if m is None:
        raise ValueError(f"{url!r}: expected udpin://HOST:PORT or udpout://HOST:PORT")
    mode, host, port_text = m.groups()
    port = int(port_text)
    if mode == "udpin":
        host = host or "0.0.0.0"
    if host == "localhost":
        host = "127.0.0.1"
    if not host or port > 65535 or (mode == "udpout" and port == 0):
        raise ValueError(f"{url!r}: bad host or port")
    return UdpUrl(mode, host, port)


def takeoff_tolerance_m(alt_m: float) -> float:
    """How close to the take-off altitude counts as "reached"."""
    return max(0.5, 0.05 * alt_m)


class Pulse:
    """Wake every waiter whenever something changed; waits re-check their predicate.

    Shared by both backends: each calls :meth:`fire` when state changes and bounds
    every wait with ``timeout_s`` (raising :class:`LinkTimeout`)."""

    def __init__(self) -> None:
        self._waiters: list[asyncio.Future[None]] = []

    def fire(self) -> None:
        waiters, self._waiters = self._waiters, []
        for w in waiters:
            if not w.done():
                w.set_result(None)

    async def wait_until(self, predicate: Callable[[], bool], timeout_s: float,
                         origin: str, what: str) -> None:
        try:
            async with asyncio.timeout(max(0.0, timeout_s)):
                while not predicate():
                    fut = asyncio.get_running_loop().create_future()
                    self._waiters.append(fut)
                    await fut
        except TimeoutError:
            raise LinkTimeout(origin, f"no {what} within {timeout_s:.1f} s") from None
