"""Builders of the messages the companion sends: checked values in, MAVLink 2 out.

Pure functions, no session state: a caller's bad value raises ValueError at once
(docs/spec/style-anchors.md §1). Setpoints follow docs/spec/mavlink-notes.md
"Offboard / guided velocity control" (SET_POSITION_TARGET_LOCAL_NED, frame
MAV_FRAME_LOCAL_NED, type_mask 3527 or 2503), take-off "Modes".
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.protocol import FRAME_LOCAL_NED, TYPE_MASK_VELOCITY, TYPE_MASK_VELOCITY_YAW

__all__ = ["STATUSTEXT_CHUNK_BYTES", "command_long_params", "statustext_messages",
           "takeoff_params", "velocity_setpoint", "velocity_values"]

STATUSTEXT_CHUNK_BYTES = 50  # STATUSTEXT.text; longer texts go out in MAVLink 2 chunks


def command_long_params(params: Sequence[float]) -> tuple[float, ...]:
    """COMMAND_LONG p1..p7 from up to seven values (missing ones are 0)."""
    p = tuple(float(x) for x in params)
    if len(p) > 7:
        raise ValueError("COMMAND_LONG has 7 parameters")
    return p + (0.0,) * (7 - len(p))


def takeoff_params(autopilot: str | None, alt_m: float) -> tuple[float, ...]:
    """MAV_CMD_NAV_TAKEOFF p1..p7 (docs/spec/mavlink-notes.md "Modes").

    PX4 reads the altitude from MIS_TAKEOFF_ALT; p7 (AMSL) is NaN, as MAVSDK sends.
    ArduPilot takes the relative altitude in p7.
    """
    nan = math.nan
    if autopilot == "px4":
        return (nan, 0.0, 0.0, nan, nan, nan, nan)
    return (0.0, 0.0, 0.0, nan, 0.0, 0.0, float(alt_m))


def velocity_values(v_ned_m_s: Sequence[float] | np.ndarray, yaw_rad: float | None,
                    ) -> np.ndarray:
    """The setpoint velocity as 3 floats; raises ValueError for a bad velocity or yaw."""
    v = np.asarray(v_ned_m_s, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"velocity setpoint must be 3 finite numbers, got {v_ned_m_s!r}")
    if yaw_rad is not None and not math.isfinite(yaw_rad):
        raise ValueError(f"yaw must be finite, got {yaw_rad}")
    return v


def velocity_setpoint(time_boot_ms: int, target: tuple[int, int], v: np.ndarray,
                      yaw_rad: float | None,
                      ) -> mavlink2.MAVLink_set_position_target_local_ned_message:
    """SET_POSITION_TARGET_LOCAL_NED, frame 1, mask 3527 (2503 with a yaw), for the
    ``v`` of :func:`velocity_values`."""
    mask = TYPE_MASK_VELOCITY if yaw_rad is None else TYPE_MASK_VELOCITY_YAW
    return mavlink2.MAVLink_set_position_target_local_ned_message(
        time_boot_ms, target[0], target[1], FRAME_LOCAL_NED, mask, 0.0, 0.0, 0.0,
        float(v[0]), float(v[1]), float(v[2]), 0.0, 0.0, 0.0,
        0.0 if yaw_rad is None else float(yaw_rad), 0.0)


def statustext_messages(text: str, severity: int, last_id: int,
                        ) -> tuple[list[mavlink2.MAVLink_statustext_message], int]:
    """STATUSTEXT messages of ``text`` and the chunk id now last used.

    Up to 50 bytes: one message with id 0 (``last_id`` unchanged); longer: 50-byte
    chunks sharing the next id (1..65535, wrapping) with their sequence numbers.
    """
    if not 0 <= severity <= 7:
        raise ValueError(f"MAV_SEVERITY is 0..7, got {severity}")
    data = text.encode("utf-8", errors="replace")
    if len(data) <= STATUSTEXT_CHUNK_BYTES:
        return [mavlink2.MAVLink_statustext_message(severity, data, 0, 0)], last_id
    chunk_id = last_id % 65535 + 1
    chunks = [data[i:i + STATUSTEXT_CHUNK_BYTES]
              for i in range(0, len(data), STATUSTEXT_CHUNK_BYTES)]
    return [mavlink2.MAVLink_statustext_message(severity, chunk, chunk_id, seq)
            for seq, chunk in enumerate(chunks)], chunk_id
