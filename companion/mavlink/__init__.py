"""The sans-I/O MAVLink 2 core: bytes and the caller's ``now_s`` in, bytes and events out.

No socket, no clock, no asyncio here (like aioquic or h11; docs/spec/style-anchors.md
§1): :class:`MavlinkSession` speaks with one autopilot, :class:`TargetSession` decodes
the target telemetry, both as :class:`DatagramSession` subclasses that never raise on
a peer's bytes; :mod:`companion.mavlink.signing` signs and checks packets
(docs/spec/mavlink-notes.md "Message signing"). The asyncio shells that carry them are
in :mod:`companion.link`.
"""

from companion.mavlink.codec import MavlinkCodec
from companion.mavlink.commands import PendingRequests
from companion.mavlink.datagram import DatagramSession, EventQueue
from companion.mavlink.events import (
    Event,
    LinkCounters,
    MessageRejected,
    SessionStatus,
    TargetMeasured,
    TargetMeasurement,
    VehicleTelemetry,
)
from companion.mavlink.modes import decode_mode, mode_command_params
from companion.mavlink.protocol import (
    COMPANION_COMPONENT_ID,
    DEFAULT_SYSTEM_ID,
    HEARTBEAT_TIMEOUT_S,
    SessionError,
)
from companion.mavlink.session import MavlinkSession
from companion.mavlink.signing import Signer, link_signers
from companion.mavlink.stamp_order import StampOrder
from companion.mavlink.target_session import TargetSession
from companion.mavlink.timesync import RTT_MAX_S, RoundTripMeter

__all__ = [
    "COMPANION_COMPONENT_ID",
    "DEFAULT_SYSTEM_ID",
    "HEARTBEAT_TIMEOUT_S",
    "RTT_MAX_S",
    "DatagramSession",
    "Event",
    "EventQueue",
    "LinkCounters",
    "MavlinkCodec",
    "MavlinkSession",
    "MessageRejected",
    "PendingRequests",
    "RoundTripMeter",
    "SessionError",
    "SessionStatus",
    "Signer",
    "StampOrder",
    "TargetMeasured",
    "TargetMeasurement",
    "TargetSession",
    "VehicleTelemetry",
    "decode_mode",
    "link_signers",
    "mode_command_params",
]
