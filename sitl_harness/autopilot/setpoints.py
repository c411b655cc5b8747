"""Offboard setpoints of the simulated autopilot: SET_POSITION_TARGET_LOCAL_NED
(``docs/spec/mavlink-notes.md`` "Offboard / guided velocity control").

The type_mask bits are honoured (3527 velocity, 2503 velocity + yaw, position, position
with velocity feed-forward, yaw or yaw rate) in MAV_FRAME_LOCAL_NED or, for velocity,
MAV_FRAME_BODY_NED; acceleration / force setpoints and partial vectors are rejected.
ArduPilot ignores setpoints outside GUIDED. Every accepted setpoint restarts or extends
the stream that PX4's OFFBOARD switch requires, and is passed to ``on_setpoint`` with the
true state it arrived in.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

from guidance.frames import ned_to_enu, wrap_pi
from sitl_harness.autopilot.dialect import (
    ACC_BITS,
    POS_BITS,
    VEL_BITS,
    YAW_IGNORE,
    YAW_RATE_IGNORE,
    finite,
)
from sitl_harness.autopilot.state import AutopilotState, Setpoint


class SetpointMixin(AutopilotState):
    """Parses and takes offboard setpoints."""

    def _on_setpoint(self, msg: Message, now_s: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        sp = self._parse_setpoint(msg, now_s)
        if sp is None:
            self._counters["setpoints_rejected"] += 1
            return
        if not self._px4 and self._mode != "GUIDED":
            self._counters["setpoints_ignored"] += 1  # ArduPilot: only in GUIDED
            return
        self._counters["setpoints_received"] += 1
        self._setpoint = sp
        if self._on_setpoint_hook is not None:
            self._on_setpoint_hook(now_s, self._state, sp.v_enu, sp.p_enu)
        if (self._stream_last_s is None
                or now_s - self._stream_last_s > self.config.stream_max_gap_s):
            self._stream_start_s = now_s  # a gap: a new stream begins
        self._stream_last_s = now_s
        if not self._px4:
            self._takeoff_z = None  # a new target overrides a guided take-off
            self._guided_sp_s = now_s
            self._guided_stopped = False
            if self._engaged_at_s is None:
                self._engaged_at_s = now_s

    def _parse_setpoint(self, msg: Message, now_s: float) -> Setpoint | None:
        """Honour the type_mask bits (notes: 3527 velocity, 2503 velocity + yaw)."""
        mask = int(msg.type_mask)
        frame = int(msg.coordinate_frame)
        groups = [mask & b for b in (POS_BITS, VEL_BITS, ACC_BITS)]
        if any(g not in (0, b) for g, b in zip(groups, (POS_BITS, VEL_BITS, ACC_BITS),
                                                strict=True)):
            return None  # part of a vector: not supported
        use_pos, use_vel, use_acc = (g == 0 for g in groups)
        if use_acc or not (use_pos or use_vel):
            return None  # acceleration / force setpoints are not simulated
        if frame not in (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_NED):
            return None
        if frame == mavlink.MAV_FRAME_BODY_NED and use_pos:
            return None
        p = v = None
        if use_pos:
            if not finite(msg.x, msg.y, msg.z):
                return None
            p = ned_to_enu(np.array([msg.x, msg.y, msg.z], dtype=float))
        if use_vel:
            if not finite(msg.vx, msg.vy, msg.vz):
                return None
            vn, ve = float(msg.vx), float(msg.vy)
            if frame == mavlink.MAV_FRAME_BODY_NED:  # forward, right -> north, east
                cy, sy = math.cos(self._yaw), math.sin(self._yaw)
                vn, ve = cy * msg.vx - sy * msg.vy, sy * msg.vx + cy * msg.vy
            v = ned_to_enu(np.array([vn, ve, msg.vz], dtype=float))
        yaw = yaw_rate = None
        if not mask & YAW_IGNORE:
            if not finite(msg.yaw):
                return None
            yaw = float(wrap_pi(float(msg.yaw)))
        elif not mask & YAW_RATE_IGNORE:
            if not finite(msg.yaw_rate):
                return None
            yaw_rate = float(msg.yaw_rate)
        return Setpoint(now_s, v, p, yaw, yaw_rate)
