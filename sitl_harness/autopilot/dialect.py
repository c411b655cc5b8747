"""The dialect tables of the simulated autopilot: MAV_RESULT names, the simulated modes and
their PX4 / ArduPilot encodings, the live parameters, the default telemetry rates and the
SET_POSITION_TARGET_LOCAL_NED type_mask bits (``docs/spec/mavlink-notes.md`` "Modes",
"Offboard / guided velocity control", "Telemetry a client expects").

Pure data and pure functions: nothing here holds vehicle state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance.frames import enu_to_ned

GRAVITY_M_S2 = 9.80665
FORCE_DISARM_MAGIC = 21196.0  # MAV_CMD_COMPONENT_ARM_DISARM param2: force

# MAV_RESULT
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED

LANDED_STATE_NAMES = {
    mavlink.MAV_LANDED_STATE_ON_GROUND: "on_ground",
    mavlink.MAV_LANDED_STATE_IN_AIR: "in_air",
    mavlink.MAV_LANDED_STATE_TAKEOFF: "takeoff",
    mavlink.MAV_LANDED_STATE_LANDING: "landing",
}

# SET_POSITION_TARGET_LOCAL_NED type_mask bits (POSITION_TARGET_TYPEMASK)
POS_BITS = 0b000000111
VEL_BITS = 0b000111000
ACC_BITS = 0b111000000
YAW_IGNORE = 1024
YAW_RATE_IGNORE = 2048

# ---------------------------------------------------------------- mode tables
# behaviour of each simulated mode
HOLD, OFFBOARD, TAKEOFF, LAND, RTL = "hold", "offboard", "takeoff", "land", "rtl"
PX4_SIMULATED = {"LOITER": HOLD, "OFFBOARD": OFFBOARD, "TAKEOFF": TAKEOFF, "LAND": LAND,
                 "RTL": RTL}
APM_SIMULATED = {"GUIDED": OFFBOARD, "LOITER": HOLD, "BRAKE": HOLD, "RTL": RTL,
                 "LAND": LAND}
APM_NUMBER = {name: num for num, name in mavutil.mode_mapping_acm.items()}
HOLD_MODE = {"px4": "LOITER", "ardupilot": "LOITER"}
OFFBOARD_MODE = {"px4": "OFFBOARD", "ardupilot": "GUIDED"}


def px4_custom_mode(name: str) -> int:
    """``(sub_mode << 24) | (main_mode << 16)`` from ``mavutil.px4_map`` (notes "Modes")."""
    _, main, sub = mavutil.px4_map[name]
    return (sub << 24) | (main << 16)


def px4_mode_name(main_mode: int, sub_mode: int) -> str | None:
    """The ``px4_map`` name of a PX4 (main, sub) mode; sub only matters for AUTO (4)."""
    for name, (_, main, sub) in mavutil.px4_map.items():
        if main == main_mode and (sub == sub_mode or main_mode != 4):
            return name
    return None


@dataclass(frozen=True)
class Param:
    """One live parameter: its value, accepted range and MAVLink type."""

    name: str
    value: float
    lo: float
    hi: float
    param_type: int = mavlink.MAV_PARAM_TYPE_REAL32


def default_params(dialect: str) -> dict[str, Param]:
    """The live parameters (PX4 / ArduPilot names, units and defaults)."""
    if dialect == "px4":
        items = [Param("MIS_TAKEOFF_ALT", 2.5, 0.0, 10000.0),  # m above home
                 Param("MPC_TKO_SPEED", 1.5, 0.1, 10.0),  # m/s climb in take-off
                 Param("MPC_LAND_SPEED", 0.7, 0.1, 10.0),  # m/s descent in land
                 Param("COM_OF_LOSS_T", 1.0, 0.05, 60.0),  # s without setpoints
                 Param("COM_DISARM_LAND", 2.0, 0.0, 60.0)]  # s after touchdown
    else:
        items = [Param("GUID_TIMEOUT", 3.0, 0.1, 60.0),  # s without velocity command
                 Param("WPNAV_SPEED_UP", 250.0, 10.0, 1000.0),  # cm/s climb
                 Param("LAND_SPEED", 50.0, 10.0, 500.0, mavlink.MAV_PARAM_TYPE_INT16),  # cm/s
                 Param("DISARM_DELAY", 2.0, 0.0, 127.0, mavlink.MAV_PARAM_TYPE_INT8)]  # s
    return {p.name: p for p in items}


# default stream intervals, s (None: only on request)
DEFAULT_INTERVALS: dict[int, float | None] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 0.5,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 0.2,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.02,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.05,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 0.02,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 0.02,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 2.0,
    mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 2.0,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 0.2,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 0.2,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: 0.1,
    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: None,
}

SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
           | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mavlink.MAV_SYS_STATUS_SENSOR_GPS
           | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
           | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
           | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_AHRS
           | mavlink.MAV_SYS_STATUS_PREARM_CHECK)


def yaw_of(v_enu: np.ndarray) -> float:
    """NED yaw (from north, clockwise) of the horizontal part of an ENU vector."""
    n, e, _ = enu_to_ned(v_enu)
    return math.atan2(e, n)


def iround(x: float) -> int:
    """The nearest integer of a number (a MAVLink integer field)."""
    return round(float(x))


def finite(*xs: float) -> bool:
    """True when every value is finite (no NaN, no infinity)."""
    return all(math.isfinite(x) for x in xs)


def param_key(x: float) -> float | str:
    """A command parameter as a comparable key (NaN equals NaN: retry detection)."""
    return "nan" if isinstance(x, float) and math.isnan(x) else float(x)

