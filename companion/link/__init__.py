"""The asyncio vehicle links and target source the daemon flies through.

:class:`VehicleLink` and :class:`TargetSource` (:mod:`companion.link.interface`) are
the interface; :func:`create_vehicle_link` and :func:`create_target_source`
(:mod:`companion.link.factory`) pick the backend a mission's ``link`` block asks for:
:class:`PymavlinkVehicleLink` (the sans-I/O :mod:`companion.mavlink` core in a UDP
shell) or ``companion.link.mavsdk_backend.MavsdkVehicleLink`` (MAVSDK 4). The MAVSDK
backend is not imported here: mavsdk loads its C library on import, so the factory
imports it only when it is asked for.
"""

from companion.link.factory import create_target_source, create_vehicle_link
from companion.link.interface import (
    BACKENDS,
    LinkError,
    LinkTimeout,
    Pulse,
    TargetSource,
    UdpUrl,
    VehicleLink,
    VehicleStatus,
    parse_udp_url,
    takeoff_tolerance_m,
)
from companion.link.pymavlink_backend import PymavlinkVehicleLink
from companion.link.target_source import PymavlinkTargetSource
from companion.link.tlog import TlogWriter
from companion.link.udp_shell import UdpShell

__all__ = [
    "BACKENDS",
    "LinkError",
    "LinkTimeout",
    "Pulse",
    "PymavlinkTargetSource",
    "PymavlinkVehicleLink",
    "TargetSource",
    "TlogWriter",
    "UdpShell",
    "UdpUrl",
    "VehicleLink",
    "VehicleStatus",
    "create_target_source",
    "create_vehicle_link",
    "parse_udp_url",
    "takeoff_tolerance_m",
]
