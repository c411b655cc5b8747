"""Frozen records and events of the MAVLink link layer (docs/spec/style-anchors.md §1).

The sans-I/O cores (:class:`companion.mavlink.session.MavlinkSession`,
:class:`companion.mavlink.target_session.TargetSession`) never call back into their owner: every
thing that happened is queued as one of these frozen dataclasses and read with
``next_event()``, as aioquic's ``quic/events.py`` does. A peer's fault (bad CRC,
unknown message, NaN telemetry, a message from the wrong system) becomes a
:class:`MessageRejected` plus a counter and never an exception.

Units and frames are in the field names (docs/spec/style-anchors.md §4): vehicle telemetry stays in
MAVLink's local NED frame at this boundary (``p_ned_m``); target measurements are
already converted to the mission's ENU frame (``p_enu_m``) by ``target_link``.
Times called ``*_s`` are the caller's monotonic clock (the ``now_s`` a datagram arrived
with), never wall time.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Counter keys of the ``rejected`` object of ``parnav run --json`` (docs/spec/cli.md). Every
# MessageRejected.reason is one of these.
REJECT_REASONS: tuple[str, ...] = (
    "malformed",  # bad CRC, bad framing, truncated, unknown message id (docs/spec/mavlink-notes.md)
    "unsigned",  # MAVLink 2 signing: unsigned packet on a link that requires signing
    "bad_signature",  # signing: signature does not verify
    "replayed",  # signing: timestamp not newer than the last one on its stream
    "invalid_values",  # NaN / inf / impossible values in an otherwise well-formed message
    "gated",  # well-formed, but from a system/component we do not listen to
)


def _frozen_vector(v: np.ndarray | None) -> np.ndarray | None:
    if v is None:
        return None
    a = np.array(v, dtype=float).reshape(3)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class VehicleTelemetry:
    """One LOCAL_POSITION_NED sample (docs/spec/mavlink-notes.md "Telemetry a client expects").

    ``arrival_s`` is the ``now_s`` at which the datagram carrying it was received
    (the latency reference of ``parnav run``); ``time_boot_ms`` is the vehicle's own
    stamp, or ``None`` when the backend does not expose it (MAVSDK).
    """

    arrival_s: float
    p_ned_m: np.ndarray  # (north, east, down), m, local frame of the autopilot
    v_ned_m_s: np.ndarray  # m/s
    time_boot_ms: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "p_ned_m", _frozen_vector(self.p_ned_m))
        object.__setattr__(self, "v_ned_m_s", _frozen_vector(self.v_ned_m_s))


@dataclass(frozen=True)
class TargetMeasurement:
    """One target observation, converted to the mission's ENU frame (z up).

    ``position_var_m2`` holds the per-axis position variances in ENU axis order when the
    source sent finite positive ones (FOLLOW_TARGET ``position_cov``), else ``None``.
    ``v_enu_m_s`` / ``a_enu_m_s2`` are ``None`` when the source did not provide them.
    ``source_msg`` is the MAVLink message name it came from.

    ``arrival_s`` is the loop time the observation is from: its arrival, or on a signed
    link its arrival minus ``sender_age_s``, the age its sender's signing timestamp
    gives it beyond the clock-offset tolerance
    (:data:`companion.mavlink.target_session.SENDER_CLOCK_TOLERANCE_S`), so that a
    packet a relay held back is as old as it really is (``now - arrival_s`` is the
    target's age for ``target_timeout``).
    """

    arrival_s: float
    timestamp_ms: int
    p_enu_m: np.ndarray
    v_enu_m_s: np.ndarray | None
    a_enu_m_s2: np.ndarray | None
    position_var_m2: np.ndarray | None
    source_msg: str
    sender_age_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("p_enu_m", "v_enu_m_s", "a_enu_m_s2", "position_var_m2"):
            object.__setattr__(self, name, _frozen_vector(getattr(self, name)))


# ----------------------------------------------------------------------------- events


@dataclass(frozen=True)
class HeartbeatReceived:
    """A heartbeat of the tracked vehicle, decoded (docs/spec/mavlink-notes.md "Heartbeat",
    "Modes").

    ``mode`` is the normalized name (``offboard``, ``hold``, ``takeoff``, ``land``,
    ``rtl``, else the raw name); ``mode_raw`` is pymavlink's name for the custom mode.
    """

    system: int
    component: int
    autopilot: str  # "px4" | "ardupilot" | "generic"
    mode: str
    armed: bool
    mode_raw: str = ""
    base_mode: int = 0
    custom_mode: int = 0
    vehicle_type: int = 0


@dataclass(frozen=True)
class VehicleConnected:
    """First heartbeat of the vehicle, or the first one after a :class:`HeartbeatLost`."""

    system: int
    component: int
    autopilot: str
    reconnected: bool = False


@dataclass(frozen=True)
class HeartbeatLost:
    """No heartbeat from the vehicle for 3 s (docs/spec/mavlink-notes.md: clients drop it after 3
    s)."""

    system: int
    silent_s: float


@dataclass(frozen=True)
class ModeChanged:
    old: str | None  # normalized names; None before the first heartbeat
    new: str


@dataclass(frozen=True)
class ArmedChanged:
    armed: bool


@dataclass(frozen=True)
class LandedStateChanged:
    """EXTENDED_SYS_STATE ``landed_state`` changed: on_ground, in_air, takeoff, landing."""

    old: str | None
    new: str


@dataclass(frozen=True)
class VehicleTelemetryUpdated:
    telemetry: VehicleTelemetry


@dataclass(frozen=True)
class TargetMeasured:
    measurement: TargetMeasurement


@dataclass(frozen=True)
class CommandAcked:
    """A COMMAND_LONG we sent was answered by COMMAND_ACK (any result, not only ACCEPTED)."""

    command_id: int  # our handle, returned by MavlinkSession.send_command
    command: int  # MAV_CMD
    result: int  # MAV_RESULT
    result_name: str  # e.g. "ACCEPTED", "DENIED"
    attempts: int


@dataclass(frozen=True)
class CommandTimedOut:
    """No COMMAND_ACK after all tries (4 x 0.5 s, docs/spec/mavlink-notes.md "Modes"), or
    superseded."""

    command_id: int
    command: int
    attempts: int
    reason: str = "no_ack"  # "no_ack" | "superseded" (same MAV_CMD sent again)


@dataclass(frozen=True)
class ParamValueReceived:
    name: str
    value: float
    param_type: int


@dataclass(frozen=True)
class ParamSetResolved:
    """PARAM_SET echoed by PARAM_VALUE (docs/spec/mavlink-notes.md: PX4 take-off needs the echo).

    ``value`` is what the vehicle reports now; it differs from the requested value
    when the vehicle refused the change.
    """

    request_id: int
    name: str
    value: float
    requested: float


@dataclass(frozen=True)
class ParamSetTimedOut:
    request_id: int
    name: str
    attempts: int


@dataclass(frozen=True)
class MessageRejected:
    """A packet we dropped; ``reason`` is one of :data:`REJECT_REASONS`."""

    reason: str
    detail: str = ""
    msg_type: str | None = None
    system: int | None = None
    component: int | None = None


@dataclass(frozen=True)
class StatusText:
    severity: int  # MAV_SEVERITY, 0 emergency .. 7 debug
    text: str
    system: int = 0
    component: int = 0


Event = (
    HeartbeatReceived
    | VehicleConnected
    | HeartbeatLost
    | ModeChanged
    | ArmedChanged
    | LandedStateChanged
    | VehicleTelemetryUpdated
    | TargetMeasured
    | CommandAcked
    | CommandTimedOut
    | ParamValueReceived
    | ParamSetResolved
    | ParamSetTimedOut
    | MessageRejected
    | StatusText
)


@dataclass(frozen=True)
class SessionStatus:
    """What the session knows about the vehicle right now."""

    connected: bool
    system_id: int | None
    autopilot: str | None  # "px4" | "ardupilot" | "generic" | None before discovery
    mode: str | None
    mode_raw: str | None
    armed: bool
    landed_state: str | None  # see LandedStateChanged
    since_heartbeat_s: float | None


@dataclass
class LinkCounters:
    """``received`` and ``rejected`` of docs/spec/cli.md's ``link`` object.

    ``received`` counts messages that passed every check and were used or at least
    accepted; every other packet is counted in exactly one ``rejected`` bucket (a
    corrupted datagram counts once in ``malformed``, however many garbled chunks it
    holds).
    """

    received: int = 0
    rejected: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REJECT_REASONS, 0))
    # of the ``invalid_values``: own positions refused as a jump no vehicle can make
    # (companion.mavlink.plausibility; the rejected keys stay those of docs/spec/cli.md)
    implausible: int = 0

    def as_dict(self) -> dict[str, object]:
        return {"received": self.received, "rejected": dict(self.rejected),
                "implausible": self.implausible}
