"""Flight-mode names of a heartbeat and the DO_SET_MODE parameters of a mode request.

docs/spec/mavlink-notes.md "Modes": decoded with pymavlink's tables
(``mavutil.interpret_px4_mode``, ``mavutil.px4_map``, ``mavutil.mode_mapping_acm``) and
normalized to ``offboard`` (PX4 OFFBOARD, ArduPilot GUIDED), ``hold`` (PX4 AUTO.LOITER,
ArduPilot LOITER and BRAKE), ``takeoff``, ``land``, ``rtl``, else the raw name. A
heartbeat without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED reads as ``unknown``.
"""

from __future__ import annotations

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.protocol import SessionError

__all__ = ["decode_mode", "mode_command_params"]

# normalized name -> pymavlink table name, per dialect (docs/spec/mavlink-notes.md "Modes")
_PX4_NORMALIZED = {"OFFBOARD": "offboard", "LOITER": "hold", "TAKEOFF": "takeoff",
                   "LAND": "land", "RTL": "rtl", "UNKNOWN": "unknown"}
_ARDUPILOT_NORMALIZED = {"GUIDED": "offboard", "LOITER": "hold", "BRAKE": "hold",
                         "LAND": "land", "RTL": "rtl"}
_PX4_REQUEST = {"offboard": "OFFBOARD", "hold": "LOITER", "takeoff": "TAKEOFF",
                "land": "LAND", "rtl": "RTL"}
_ARDUPILOT_REQUEST = {"offboard": "GUIDED", "hold": "LOITER", "land": "LAND", "rtl": "RTL"}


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
