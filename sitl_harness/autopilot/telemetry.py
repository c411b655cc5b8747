"""Telemetry of the simulated autopilot: the message builders and the stream schedule.

The streams a client expects (``docs/spec/mavlink-notes.md`` "Telemetry a client
expects", "Heartbeat"): HEARTBEAT, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, ATTITUDE,
ATTITUDE_QUATERNION, HOME_POSITION, GPS_GLOBAL_ORIGIN, EXTENDED_SYS_STATE, SYS_STATUS,
VFR_HUD, GPS_RAW_INT, ALTITUDE, each at its interval (``DEFAULT_INTERVALS``, changed by
SET_MESSAGE_INTERVAL), and AUTOPILOT_VERSION on request. Internal state is ENU; every
message carries NED, converted with :mod:`guidance.frames`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import ClassVar

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

from guidance.frames import enu_to_ned
from sitl_harness.autopilot.dialect import SENSORS, iround, yaw_of
from sitl_harness.autopilot.state import AutopilotState


class TelemetryMixin(AutopilotState):
    """Builds every telemetry message from the state and emits the due streams."""

    def _emit_streams(self, now_s: float) -> None:
        for mid, interval in self._intervals.items():
            if not interval:
                continue
            due = self._due.get(mid, now_s)
            if now_s + 1e-9 < due:
                continue
            self._queue(self._BUILDERS[mid](self))
            due += interval
            self._due[mid] = due if due > now_s else now_s + interval

    def _boot_ms(self) -> int:
        t, boot = self._clock_times()
        return iround((t - boot) * 1000.0) & 0xFFFFFFFF

    def _time_us(self) -> int:
        t, boot = self._clock_times()
        return iround((t - boot) * 1e6)

    def _time_ns(self, now_s: float) -> int:
        _, boot = self._clock_times()
        return iround((now_s - boot) * 1e9)

    def _geodetic(self, p_enu: np.ndarray) -> tuple[int, int, float]:
        lat, lon, alt = self.config.origin.ned_to_geodetic(enu_to_ned(p_enu))
        return iround(lat * 1e7), iround(lon * 1e7), alt

    def _heartbeat(self) -> Message:
        if self._px4:
            base = mavutil.px4_map[self._mode][0]
            autopilot = mavlink.MAV_AUTOPILOT_PX4
        else:
            base = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                    | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
                    | (mavlink.MAV_MODE_FLAG_GUIDED_ENABLED if self._mode == "GUIDED" else 0))
            autopilot = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        base |= mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self._armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_ACTIVE if self._armed else mavlink.MAV_STATE_STANDBY
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, autopilot, base, self.custom_mode, status, 3)

    def _local_position(self) -> Message:
        p, v = enu_to_ned(self._state.p_m), enu_to_ned(self._state.v_m_s)
        return mavlink.MAVLink_local_position_ned_message(
            self._boot_ms(), *(float(x) for x in p), *(float(x) for x in v))

    def _global_position(self) -> Message:
        lat, lon, alt = self._geodetic(self._state.p_m)
        v_cm = [int(np.clip(round(x * 100.0), -32767, 32767))
                for x in enu_to_ned(self._state.v_m_s)]
        hdg = iround(math.degrees(self._yaw) * 100.0) % 36000
        rel = iround((self._state.p_m[2] - self._home[2]) * 1000.0)
        return mavlink.MAVLink_global_position_int_message(
            self._boot_ms(), lat, lon, iround(alt * 1000.0), rel, *v_cm, hdg)

    def _attitude(self) -> Message:
        r, p, y = self.attitude
        return mavlink.MAVLink_attitude_message(self._boot_ms(), r, p, y, *self._rates)

    def _attitude_quaternion(self) -> Message:
        r, p, y = self.attitude
        cr, sr = math.cos(r / 2), math.sin(r / 2)
        cp, sp = math.cos(p / 2), math.sin(p / 2)
        cy, sy = math.cos(y / 2), math.sin(y / 2)
        q = (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
             cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)
        return mavlink.MAVLink_attitude_quaternion_message(self._boot_ms(), *q, *self._rates)

    def _home_position(self) -> Message:
        lat, lon, alt = self._geodetic(self._home)
        h = enu_to_ned(self._home)
        return mavlink.MAVLink_home_position_message(
            lat, lon, iround(alt * 1000.0), float(h[0]), float(h[1]), float(h[2]),
            (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, self._time_us())

    def _gps_global_origin(self) -> Message:
        o = self.config.origin
        return mavlink.MAVLink_gps_global_origin_message(
            iround(o.lat_deg * 1e7), iround(o.lon_deg * 1e7),
            iround(o.alt_m * 1000.0), self._time_us())

    def _extended_sys_state(self) -> Message:
        return mavlink.MAVLink_extended_sys_state_message(
            mavlink.MAV_VTOL_STATE_UNDEFINED, self._landed)

    def _sys_status(self) -> Message:
        return mavlink.MAVLink_sys_status_message(
            SENSORS, SENSORS, SENSORS, 150, 16200, -1, 100, 0, 0, 0, 0, 0, 0)

    def _vfr_hud(self) -> Message:
        v = self._state.v_m_s
        gs = float(np.hypot(v[0], v[1]))
        _, _, alt = self._geodetic(self._state.p_m)
        throttle = 50 if self._armed and not self._on_ground() else 0
        return mavlink.MAVLink_vfr_hud_message(
            gs, gs, iround(math.degrees(self._yaw)) % 360, throttle, alt, float(v[2]))

    def _gps_raw(self) -> Message:
        lat, lon, alt = self._geodetic(self._state.p_m)
        v = self._state.v_m_s
        gs = float(np.hypot(v[0], v[1]))
        cog = iround(math.degrees(yaw_of(v)) * 100.0) % 36000 if gs > 0.1 else 65535
        return mavlink.MAVLink_gps_raw_int_message(
            self._time_us(), mavlink.GPS_FIX_TYPE_3D_FIX, lat, lon, iround(alt * 1000.0),
            80, 120, min(iround(gs * 100.0), 65534), cog, 14)

    def _altitude(self) -> Message:
        z = float(self._state.p_m[2])
        _, _, amsl = self._geodetic(self._state.p_m)
        g = self.config.ground_z_m
        return mavlink.MAVLink_altitude_message(
            self._time_us(), amsl, amsl, z, z - float(self._home[2]), z - g, z - g)

    def _autopilot_version(self) -> Message:
        caps = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | (mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE if self._px4
                   else mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST))
        # PX4 v1.14.0 / ArduCopter 4.5.0, official releases (type 255)
        version = (1 << 24 | 14 << 16 | 255) if self._px4 else (4 << 24 | 5 << 16 | 255)
        uid = 0x5041524E_41560000 | self.config.system_id  # "PARNAV" + system id
        return mavlink.MAVLink_autopilot_version_message(
            caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid)

    _BUILDERS: ClassVar[dict[int, Callable[[TelemetryMixin], Message]]] = {
        mavlink.MAVLINK_MSG_ID_HEARTBEAT: _heartbeat,
        mavlink.MAVLINK_MSG_ID_SYS_STATUS: _sys_status,
        mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _extended_sys_state,
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _local_position,
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _global_position,
        mavlink.MAVLINK_MSG_ID_ATTITUDE: _attitude,
        mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: _attitude_quaternion,
        mavlink.MAVLINK_MSG_ID_HOME_POSITION: _home_position,
        mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: _gps_global_origin,
        mavlink.MAVLINK_MSG_ID_VFR_HUD: _vfr_hud,
        mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: _gps_raw,
        mavlink.MAVLINK_MSG_ID_ALTITUDE: _altitude,
        mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: _autopilot_version,
    }
