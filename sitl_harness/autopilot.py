"""A sans-I/O simulated autopilot (PX4 or ArduPilot Copter flavour) for the SITL harness.

No sockets and no clock, like aioquic's ``QuicConnection`` (docs/spec/style-anchors.md §1): decoded
pymavlink messages enter through :meth:`SimulatedAutopilot.receive` with the time they
arrived, :meth:`SimulatedAutopilot.tick` advances the vehicle model to a given time in
fixed physics steps and returns the pymavlink messages to send. The asyncio shell in
``sitl_harness.server`` packs them, applies link faults and owns the sockets.

What it does follows ``docs/spec/mavlink-notes.md`` ("notes" below):

- identity and heartbeat (notes "Identities", "Heartbeat"): system 1, component 1,
  type 2 (quadrotor), autopilot 12 (PX4) or 3 (ArduPilot); ``base_mode`` carries
  CUSTOM_MODE_ENABLED and SAFETY_ARMED while armed; 1 Hz plus one at once after every
  arm or mode change.
- modes (notes "Modes"), encoded with pymavlink's tables (``mavutil.px4_map``,
  ``mavutil.mode_mapping_acm``): PX4 OFFBOARD, LOITER (AUTO.LOITER, hold), TAKEOFF,
  LAND, RTL; ArduPilot GUIDED, LOITER, RTL, LAND, BRAKE. Other known modes are DENIED
  (not simulated), unknown ones UNSUPPORTED. MAV_CMD_DO_SET_MODE (176) and the SET_MODE
  message (acknowledged with ``command = 11`` as ArduPilot does).
- commands: COMMAND_LONG and COMMAND_INT, each answered by one COMMAND_ACK. A client
  retry (same sender, command and parameters within ``retry_window_s`` of an accepted
  command, with no arm or mode change since) is acknowledged again with the same result
  and not acted on twice. A retry of a rejected command is evaluated again: it never
  acted, so it cannot act twice.
- offboard rules (notes "Offboard / guided velocity control"): PX4 refuses OFFBOARD
  (TEMPORARILY_REJECTED) unless setpoints have streamed at more than 2 Hz for about the
  last second, and leaves it for hold after ``COM_OF_LOSS_T`` without setpoints, with a
  STATUSTEXT; ArduPilot GUIDED stops the vehicle (and stays GUIDED) after
  ``GUID_TIMEOUT`` without a new velocity command, and ignores setpoints outside GUIDED.
- telemetry (notes "Telemetry a client expects"): LOCAL_POSITION_NED (50 Hz),
  GLOBAL_POSITION_INT, ATTITUDE, ATTITUDE_QUATERNION, HOME_POSITION, GPS_GLOBAL_ORIGIN,
  EXTENDED_SYS_STATE, SYS_STATUS (with the pre-arm bit 1<<28), VFR_HUD, GPS_RAW_INT,
  ALTITUDE; AUTOPILOT_VERSION on request. SET_MESSAGE_INTERVAL (511), REQUEST_MESSAGE
  (512), GET_MESSAGE_INTERVAL (510), GET_HOME_POSITION (410) and
  REQUEST_AUTOPILOT_CAPABILITIES (520) are honoured. Parameters: PARAM_REQUEST_LIST /
  READ and PARAM_SET with the PARAM_VALUE echo; the parameters are live (take-off
  altitude, climb and landing speeds, offboard / guided timeouts, disarm delay).

The vehicle flies through :func:`sitl_harness.models.vehicle.advance`: a first-order
velocity response (``time_constant_s``) with an acceleration bound, and in OFFBOARD /
GUIDED the mission's limits (speed bounds, M1, M2) exactly as the offline simulator
applies them to the companion's setpoints. The autopilot's own modes (hold, take-off,
land, RTL) may stop the vehicle: they use ``v_min = 0`` and no angle-rate bounds, as a
multicopter's position controller does. Internal state is ENU (z up); MAVLink is NED,
converted only with :mod:`guidance.frames`.

Contact with obstacles is not checked here but through ``on_step``: a callable
``on_step(t_s, previous_state, new_state)`` called after every physics step, so a
swept-volume checker (:mod:`sitl_harness.contact`) sees every segment the vehicle
flies; :meth:`SimulatedAutopilot.announce` lets it report a contact as STATUSTEXT.
``on_setpoint(t_s, state, v_enu, p_enu)`` sees every accepted offboard setpoint with
the true state it arrived in, so the same checker can judge where each setpoint leads.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from guidance.frames import direction, enu_to_ned, ned_to_enu, wrap_pi
from guidance.geodesy import GeodeticOrigin
from guidance.limits import FlightState, RateLimits
from sitl_harness.models.vehicle import VehicleDynamics, VehicleState, advance

Message = mavlink.MAVLink_message
StepHook = Callable[[float, VehicleState, VehicleState], None]
# on_setpoint(t_s, state, v_enu | None, p_enu | None): every accepted offboard setpoint
SetpointHook = Callable[[float, VehicleState, "np.ndarray | None", "np.ndarray | None"], None]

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
_POS_BITS = 0b000000111
_VEL_BITS = 0b000111000
_ACC_BITS = 0b111000000
_YAW_IGNORE = 1024
_YAW_RATE_IGNORE = 2048

# ---------------------------------------------------------------- mode tables
# behaviour of each simulated mode
HOLD, OFFBOARD, TAKEOFF, LAND, RTL = "hold", "offboard", "takeoff", "land", "rtl"
_PX4_SIMULATED = {"LOITER": HOLD, "OFFBOARD": OFFBOARD, "TAKEOFF": TAKEOFF, "LAND": LAND,
                  "RTL": RTL}
_APM_SIMULATED = {"GUIDED": OFFBOARD, "LOITER": HOLD, "BRAKE": HOLD, "RTL": RTL,
                  "LAND": LAND}
_APM_NUMBER = {name: num for num, name in mavutil.mode_mapping_acm.items()}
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
    name: str
    value: float
    lo: float
    hi: float
    param_type: int = mavlink.MAV_PARAM_TYPE_REAL32


def _default_params(dialect: str) -> dict[str, Param]:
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


# ---------------------------------------------------------------- configuration
@dataclass(frozen=True)
class AutopilotConfig:
    """Everything the core needs; nothing here knows about missions or sockets."""

    dialect: str = "px4"  # "px4" | "ardupilot"
    system_id: int = 1
    component_id: int = 1
    origin: GeodeticOrigin = field(
        default_factory=lambda: GeodeticOrigin(47.397742, 8.545594, 488.0))
    limits: RateLimits = field(default_factory=RateLimits)  # the vehicle's mission limits
    time_constant_s: float = 0.3  # first-order velocity response
    max_accel_m_s2: float | None = 8.0
    physics_dt_s: float = 0.01
    max_steps_per_tick: int = 50  # bounded work per tick(); older time is skipped
    max_yaw_rate_rad_s: float = math.radians(90.0)
    position_gain_1_s: float = 1.0  # position setpoints, RTL: v = k (p_sp - p)
    rtl_speed_m_s: float = 5.0
    ground_z_m: float = 0.0  # ENU height of the ground
    retry_window_s: float = 2.0  # command de-duplication window
    stream_min_s: float = 0.9  # PX4: setpoints must have streamed this long ...
    stream_max_gap_s: float = 0.5  # ... with no gap above this (> 2 Hz)
    attitude_filter_s: float = 0.05  # low-pass on the acceleration used for attitude

    def __post_init__(self) -> None:
        if self.dialect not in ("px4", "ardupilot"):
            raise ValueError(f"dialect must be 'px4' or 'ardupilot', got {self.dialect!r}")
        if not 1 <= self.system_id <= 255 or not 1 <= self.component_id <= 255:
            raise ValueError("system and component ids must be in 1..255")
        if not self.physics_dt_s > 0:
            raise ValueError("physics_dt_s must be > 0")


@dataclass(frozen=True)
class _Setpoint:
    t_s: float  # when it arrived
    v_enu: np.ndarray | None  # velocity (or feed-forward with a position)
    p_enu: np.ndarray | None  # position target
    yaw_rad: float | None  # NED yaw target
    yaw_rate_rad_s: float | None


@dataclass
class _Recent:
    params: tuple
    t_s: float
    result: int
    version: int


# default stream intervals, s (None: only on request)
_DEFAULT_INTERVALS: dict[int, float | None] = {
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

_SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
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


def _yaw_of(v_enu: np.ndarray) -> float:
    """NED yaw (from north, clockwise) of the horizontal part of an ENU vector."""
    n, e, _ = enu_to_ned(v_enu)
    return math.atan2(e, n)


def _iround(x: float) -> int:
    return round(float(x))


def _finite(*xs: float) -> bool:
    return all(math.isfinite(x) for x in xs)


def _param_key(x: float) -> float | str:
    return "nan" if isinstance(x, float) and math.isnan(x) else float(x)


class SimulatedAutopilot:
    """The simulated flight controller (see the module docstring)."""

    def __init__(self, initial_state: VehicleState, config: AutopilotConfig | None = None, *,
                 start: str = "air", on_step: StepHook | None = None,
                 on_setpoint: SetpointHook | None = None) -> None:
        if start not in ("air", "ground"):
            raise ValueError(f"start must be 'air' or 'ground', got {start!r}")
        self.config = c = config or AutopilotConfig()
        self._on_step = on_step
        self._on_setpoint_hook = on_setpoint
        self._px4 = c.dialect == "px4"
        self._modes = _PX4_SIMULATED if self._px4 else _APM_SIMULATED
        self._params = _default_params(c.dialect)
        lim = c.limits
        self._dyn_follow = VehicleDynamics(lim, c.time_constant_s, c.max_accel_m_s2)
        self._dyn_auto = VehicleDynamics(RateLimits(0.0, lim.v_max_m_s), c.time_constant_s,
                                         c.max_accel_m_s2)

        p = np.asarray(initial_state.p_m, dtype=float).copy()
        f = initial_state.flight
        if start == "ground":
            p[2] = c.ground_z_m
        self._state = VehicleState(p, np.zeros(3), replace(f, v_m_s=0.0))  # hovering
        self._yaw = _yaw_of(direction(0.0, f.varpi_rad))
        self._roll = self._pitch = 0.0
        self._rates = (0.0, 0.0, 0.0)
        self._acc_ned = np.zeros(3)
        self._armed = start == "air"
        self._mode = HOLD_MODE[c.dialect]
        self._landed = (mavlink.MAV_LANDED_STATE_IN_AIR if start == "air"
                        else mavlink.MAV_LANDED_STATE_ON_GROUND)
        self._home = np.array([p[0], p[1], c.ground_z_m])
        self._takeoff_z: float | None = None  # climbing to this ENU height
        self._takeoff_xy = p[:2].copy()
        self._touchdown_s: float | None = None
        self._setpoint: _Setpoint | None = None
        self._stream_start_s: float | None = None  # first setpoint of the current stream
        self._stream_last_s: float | None = None
        self._guided_sp_s: float | None = None  # ArduPilot: last setpoint taken in GUIDED
        self._guided_stopped = False
        self._engaged_at_s: float | None = None
        self._now = 0.0  # arrival time of the message being handled
        self._version = 0  # bumped on every arm / mode change (retry de-duplication)
        self._recent: dict[tuple, _Recent] = {}

        self._t: float | None = None  # physics time
        self._boot_s: float | None = None
        self._intervals = dict(_DEFAULT_INTERVALS)
        self._due: dict[int, float] = {}
        self._outbox: list[Message] = []
        self._counters: Counter[str] = Counter()
        self._rx_types: Counter[str] = Counter()
        self._tx_types: Counter[str] = Counter()
        self._cmd_ids: Counter[str] = Counter()

    # ================================================================ read-only state
    @property
    def dialect(self) -> str:
        return self.config.dialect

    @property
    def mode(self) -> str:
        """Flight mode name: ``mavutil.px4_map`` names (PX4) or ``mode_mapping_acm`` ones."""
        return self._mode

    @property
    def custom_mode(self) -> int:
        return px4_custom_mode(self._mode) if self._px4 else _APM_NUMBER[self._mode]

    @property
    def armed(self) -> bool:
        return self._armed

    @property
    def landed_state(self) -> str:
        return LANDED_STATE_NAMES[self._landed]

    @property
    def vehicle_state(self) -> VehicleState:
        return self._state

    @property
    def position_enu(self) -> np.ndarray:
        return self._state.p_m.copy()

    @property
    def position_ned(self) -> np.ndarray:
        return enu_to_ned(self._state.p_m)

    @property
    def velocity_enu(self) -> np.ndarray:
        return self._state.v_m_s.copy()

    @property
    def velocity_ned(self) -> np.ndarray:
        return enu_to_ned(self._state.v_m_s)

    @property
    def yaw_rad(self) -> float:
        """NED yaw, (-pi, pi]."""
        return float(wrap_pi(self._yaw))

    @property
    def attitude(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in radians, NED / FRD convention."""
        return self._roll, self._pitch, self.yaw_rad

    @property
    def home_enu(self) -> np.ndarray:
        return self._home.copy()

    @property
    def sim_time_s(self) -> float | None:
        return self._t

    @property
    def engaged_at_s(self) -> float | None:
        """When external control first took over: PX4 entered OFFBOARD, or ArduPilot
        took its first setpoint in GUIDED (GUIDED alone is also its take-off mode)."""
        return self._engaged_at_s

    @property
    def params(self) -> dict[str, float]:
        return {k: p.value for k, p in self._params.items()}

    @property
    def counters(self) -> dict[str, Any]:
        """Counters, plus ``rejected`` (total of malformed, invalid and refused input)."""
        c = dict(self._counters)
        for key in ("received", "malformed", "ignored", "not_for_us", "setpoints_received",
                    "setpoints_rejected", "setpoints_ignored", "commands_received",
                    "commands_acked", "commands_deduplicated", "params_rejected",
                    "state_changes", "handler_errors"):
            c.setdefault(key, 0)
        c["rejected"] = c["malformed"] + c["setpoints_rejected"] + c["params_rejected"]
        c["received_by_type"] = dict(self._rx_types)
        c["sent_by_type"] = dict(self._tx_types)
        c["commands_by_id"] = dict(self._cmd_ids)
        return c

    def message_interval_s(self, msg_id: int) -> float | None:
        return self._intervals.get(msg_id)

    # ================================================================ input
    def receive(self, msg: Message, now_s: float) -> None:
        """Handle one decoded message that arrived at ``now_s``; never raises for bad input."""
        self._clock(now_s)
        self._counters["received"] += 1
        try:
            kind = msg.get_type()
        except Exception:  # not a pymavlink message at all
            self._counters["malformed"] += 1
            return
        self._rx_types[kind] += 1
        if kind in ("BAD_DATA", "UNKNOWN") or kind.startswith("UNKNOWN_"):
            self._counters["malformed" if kind == "BAD_DATA" else "ignored"] += 1
            return
        handler = self._HANDLERS.get(kind)
        if handler is None:
            self._counters["ignored"] += 1
            return
        try:
            handler(self, msg, now_s)
        except (AttributeError, TypeError, ValueError, OverflowError):
            self._counters["malformed"] += 1  # fields a peer filled in wrongly
        except Exception:  # a bug here must not take the vehicle down; tests watch it
            self._counters["handler_errors"] += 1

    def tick(self, now_s: float) -> list[Message]:
        """Advance the model to ``now_s`` and return every message to send since last time."""
        self._clock(now_s)
        dt = self.config.physics_dt_s
        n = math.floor((now_s - self._t) / dt + 1e-9)
        if n > self.config.max_steps_per_tick:
            skipped = n - self.config.max_steps_per_tick
            self._counters["physics_steps_skipped"] += skipped
            self._t += skipped * dt
            n = self.config.max_steps_per_tick
        for _ in range(max(n, 0)):
            self._t += dt
            self._step(self._t, dt)
        self._emit_streams(now_s)
        return self.take_outgoing()

    def take_outgoing(self) -> list[Message]:
        """Messages queued since the last call (replies to :meth:`receive`, telemetry)."""
        out, self._outbox = self._outbox, []
        return out

    # ================================================================ physics
    def _clock(self, now_s: float) -> None:
        if self._t is None:
            self._t = self._boot_s = float(now_s)

    def _on_ground(self) -> bool:
        return self._state.p_m[2] <= self.config.ground_z_m + 1e-6

    def _step(self, t: float, dt: float) -> None:
        self._check_timeouts(t)
        prev = self._state
        yaw_target: float | None = None
        if not self._armed:
            new = self._unpowered(prev, dt)
        else:
            v_cmd, dyn, yaw_target = self._control(t)
            if self._on_ground() and v_cmd[2] <= 0.0:
                new = VehicleState(prev.p_m.copy(), np.zeros(3), replace(prev.flight, v_m_s=0.0))
            else:
                new = advance(prev, v_cmd, dt, dyn)
                new = self._clamp_ground(new)
        self._update_attitude(prev, new, dt, yaw_target)
        self._state = new
        self._update_phase(t)
        if self._on_step is not None:
            self._on_step(t, prev, new)

    def _unpowered(self, s: VehicleState, dt: float) -> VehicleState:
        if self._on_ground():
            return VehicleState(s.p_m.copy(), np.zeros(3), replace(s.flight, v_m_s=0.0))
        v = s.v_m_s + np.array([0.0, 0.0, -GRAVITY_M_S2 * dt])  # motors off: free fall
        p = s.p_m + dt * 0.5 * (s.v_m_s + v)
        return self._clamp_ground(VehicleState(p, v, FlightState.from_velocity(
            v, s.flight.mu_rad, s.flight.varpi_rad)))

    def _clamp_ground(self, s: VehicleState) -> VehicleState:
        g = self.config.ground_z_m
        if s.p_m[2] >= g:
            return s
        p = s.p_m.copy()
        p[2] = g
        v = s.v_m_s.copy()
        v[2] = max(v[2], 0.0)
        return VehicleState(p, v, replace(s.flight, v_m_s=float(np.linalg.norm(v))))

    def _control(self, t: float) -> tuple[np.ndarray, VehicleDynamics, float | None]:
        """Velocity command (ENU), the envelope that applies, and a yaw target (or None)."""
        beh = self._modes[self._mode]
        p = self._state.p_m
        k = self.config.position_gain_1_s
        if self._takeoff_z is not None:
            xy = k * (self._takeoff_xy - p[:2])
            vz = float(np.clip(k * (self._takeoff_z - p[2]), -self._climb_rate(),
                               self._climb_rate()))
            return np.array([xy[0], xy[1], vz]), self._dyn_auto, None
        if beh == OFFBOARD:
            sp = self._setpoint
            if sp is None or (not self._px4 and (self._guided_sp_s is None
                                                 or self._guided_stopped)):
                return np.zeros(3), self._dyn_auto, None
            return self._follow(sp), self._dyn_follow, self._setpoint_yaw(sp)
        if beh == LAND:
            return np.array([0.0, 0.0, -self._land_speed()]), self._dyn_auto, None
        if beh == RTL:
            d = self._home[:2] - p[:2]
            dist = float(np.linalg.norm(d))
            if dist > 1.0:
                v = d / dist * min(self.config.rtl_speed_m_s, k * dist)
                return np.array([v[0], v[1], 0.0]), self._dyn_auto, _yaw_of(
                    np.array([d[0], d[1], 0.0]))
            xy = k * d
            return np.array([xy[0], xy[1], -self._land_speed()]), self._dyn_auto, None
        return np.zeros(3), self._dyn_auto, None  # hold, brake

    def _follow(self, sp: _Setpoint) -> np.ndarray:
        if sp.p_enu is None:
            return sp.v_enu
        v = (sp.v_enu if sp.v_enu is not None else np.zeros(3)) + \
            self.config.position_gain_1_s * (sp.p_enu - self._state.p_m)
        n = float(np.linalg.norm(v))
        v_max = self.config.limits.v_max_m_s
        return v * (v_max / n) if n > v_max else v

    def _setpoint_yaw(self, sp: _Setpoint) -> float | None:
        if sp.yaw_rad is not None:
            return sp.yaw_rad
        if sp.yaw_rate_rad_s is not None:
            return self._yaw + sp.yaw_rate_rad_s * self.config.physics_dt_s
        return None

    def _update_attitude(self, prev: VehicleState, new: VehicleState, dt: float,
                         yaw_target: float | None) -> None:
        """Yaw toward its target (rate limited); roll / pitch tilt the thrust so it gives
        the (low-passed) acceleration of the step: a plausible, not a dynamic, attitude."""
        if yaw_target is None and self._armed and not self._on_ground():
            v_h = new.v_m_s[:2]
            if float(np.hypot(*v_h)) > 0.5:
                yaw_target = _yaw_of(new.v_m_s)
        yaw0, roll0, pitch0 = self._yaw, self._roll, self._pitch
        if yaw_target is not None:
            max_step = self.config.max_yaw_rate_rad_s * dt
            self._yaw = float(wrap_pi(self._yaw + float(np.clip(
                wrap_pi(yaw_target - self._yaw), -max_step, max_step))))
        a = enu_to_ned((new.v_m_s - prev.v_m_s) / dt)
        alpha = min(1.0, dt / max(self.config.attitude_filter_s, dt))
        self._acc_ned = self._acc_ned + alpha * (a - self._acc_ned)
        if not self._armed or self._on_ground():
            self._roll = self._pitch = 0.0
        else:
            an, ae, ad = self._acc_ned
            cy, sy = math.cos(self._yaw), math.sin(self._yaw)
            a_fwd, a_right = cy * an + sy * ae, -sy * an + cy * ae
            up = max(GRAVITY_M_S2 - ad, 0.1 * GRAVITY_M_S2)
            lim = math.radians(60.0)
            self._pitch = float(np.clip(math.atan2(-a_fwd, up), -lim, lim))
            self._roll = float(np.clip(math.atan2(a_right * math.cos(self._pitch), up),
                                       -lim, lim))
        self._rates = ((self._roll - roll0) / dt, (self._pitch - pitch0) / dt,
                       float(wrap_pi(self._yaw - yaw0)) / dt)

    # ================================================================ mode logic
    def _param(self, name: str) -> float:
        return self._params[name].value

    def _climb_rate(self) -> float:
        return self._param("MPC_TKO_SPEED") if self._px4 else self._param("WPNAV_SPEED_UP") / 100

    def _land_speed(self) -> float:
        return self._param("MPC_LAND_SPEED") if self._px4 else self._param("LAND_SPEED") / 100

    def _disarm_delay(self) -> float:
        return self._param("COM_DISARM_LAND") if self._px4 else self._param("DISARM_DELAY")

    def _check_timeouts(self, t: float) -> None:
        beh = self._modes[self._mode]
        if beh != OFFBOARD or self._takeoff_z is not None:
            return
        last = self._setpoint.t_s if self._setpoint is not None else None
        if self._px4:
            if last is None or t - last > self._param("COM_OF_LOSS_T"):
                self._set_mode(HOLD_MODE["px4"], autonomous=True)
                self._statustext(mavlink.MAV_SEVERITY_WARNING,
                                 "Failsafe activated: offboard signal lost, holding")
                self._counters["offboard_loss_failsafes"] += 1
        elif (self._guided_sp_s is not None and not self._guided_stopped
              and self._setpoint is not None and self._setpoint.p_enu is None
              and t - self._guided_sp_s > self._param("GUID_TIMEOUT")):
            self._guided_stopped = True  # ArduPilot: stop, stay in GUIDED
            self._counters["guided_timeouts"] += 1

    def _update_phase(self, t: float) -> None:
        z = self._state.p_m[2]
        beh = self._modes[self._mode]
        if not self._armed:
            self._landed = (mavlink.MAV_LANDED_STATE_ON_GROUND if self._on_ground()
                            else mavlink.MAV_LANDED_STATE_IN_AIR)
            return
        if self._takeoff_z is not None:
            self._landed = mavlink.MAV_LANDED_STATE_TAKEOFF
            if z >= self._takeoff_z - 0.1:
                self._takeoff_z = None
                self._landed = mavlink.MAV_LANDED_STATE_IN_AIR
                if self._px4:
                    self._set_mode(HOLD_MODE["px4"], autonomous=True)
            return
        descending = beh == LAND or (beh == RTL and float(np.linalg.norm(
            self._home[:2] - self._state.p_m[:2])) <= 1.0)
        if self._on_ground():
            self._landed = mavlink.MAV_LANDED_STATE_ON_GROUND
            if descending:
                if self._touchdown_s is None:
                    self._touchdown_s = t
                elif t - self._touchdown_s >= self._disarm_delay():
                    self._touchdown_s = None
                    self._set_armed(False, autonomous=True)
                    self._statustext(mavlink.MAV_SEVERITY_INFO, "Landing detected, disarmed")
            return
        self._touchdown_s = None
        self._landed = (mavlink.MAV_LANDED_STATE_LANDING if descending
                        else mavlink.MAV_LANDED_STATE_IN_AIR)

    def _changed(self) -> None:
        """Arm or mode changed: heartbeat now (notes "Heartbeat"), next one in 1 s."""
        self._version += 1
        self._counters["state_changes"] += 1
        self._queue(self._heartbeat())
        hb = mavlink.MAVLINK_MSG_ID_HEARTBEAT
        interval = self._intervals.get(hb)
        if interval and self._t is not None:
            self._due[hb] = self._t + interval

    def _set_mode(self, name: str, *, autonomous: bool = False) -> None:
        if name == self._mode:
            return
        self._mode = name
        self._takeoff_z = None
        self._touchdown_s = None
        beh = self._modes[name]
        if beh == OFFBOARD and not self._px4:
            self._guided_sp_s = None  # ArduPilot enters GUIDED holding position
            self._guided_stopped = False
        if autonomous:
            self._counters["autonomous_mode_changes"] += 1
        self._changed()

    def _set_armed(self, armed: bool, *, autonomous: bool = False) -> None:
        if armed == self._armed:
            return
        self._armed = armed
        if autonomous:
            self._counters["autonomous_disarms"] += 1
        if armed:
            self._home = np.array([self._state.p_m[0], self._state.p_m[1],
                                   self._state.p_m[2]])
        else:
            self._takeoff_z = None
        self._changed()

    def _stream_ok(self, now_s: float) -> bool:
        """PX4: setpoints more often than 2 Hz for about the last second (notes)."""
        last, start = self._stream_last_s, self._stream_start_s
        if last is None or start is None or now_s - last > self.config.stream_max_gap_s:
            return False
        return now_s - start >= self.config.stream_min_s

    def _request_mode(self, name: str | None, now_s: float) -> int:
        if name is None:
            return UNSUPPORTED
        if name not in self._modes:
            self._statustext(mavlink.MAV_SEVERITY_WARNING, f"Mode {name} is not simulated")
            return DENIED
        if name == self._mode:
            return ACCEPTED
        beh = self._modes[name]
        if beh == OFFBOARD and self._px4 and not self._stream_ok(now_s):
            self._statustext(mavlink.MAV_SEVERITY_CRITICAL,
                             "Switching to Offboard is currently not available")
            return TEMPORARILY_REJECTED
        if beh == TAKEOFF:
            return self._start_takeoff(None, relative=False)
        self._set_mode(name)
        if beh == OFFBOARD and self._px4 and self._engaged_at_s is None:
            self._engaged_at_s = now_s
        return ACCEPTED

    def _start_takeoff(self, alt: float | None, *, relative: bool) -> int:
        """PX4: ``alt`` AMSL (NaN: MIS_TAKEOFF_ALT above home); ArduPilot: above home."""
        if not self._armed:
            self._statustext(mavlink.MAV_SEVERITY_CRITICAL, "Takeoff denied: disarmed")
            return DENIED
        home_z = self._home[2]
        if self._px4:
            z = home_z + self._param("MIS_TAKEOFF_ALT")
            if alt is not None and math.isfinite(alt):
                z_alt = alt + home_z if relative else alt - self.config.origin.alt_m
                if z_alt > home_z + 0.5:
                    z = z_alt
            self._set_mode("TAKEOFF")
        else:
            if self._mode != "GUIDED" or not self._on_ground():
                return DENIED
            if alt is None or not math.isfinite(alt) or alt <= 0:
                return DENIED
            z = home_z + alt
            self._setpoint = None
            self._guided_sp_s = None
        self._takeoff_z = max(z, float(self._state.p_m[2]))
        self._takeoff_xy = self._state.p_m[:2].copy()
        self._landed = mavlink.MAV_LANDED_STATE_TAKEOFF
        return ACCEPTED

    # ================================================================ commands
    def _for_us(self, target_system: int, target_component: int | None) -> bool:
        c = self.config
        ok = target_system in (0, c.system_id) and (
            target_component is None or target_component in (0, c.component_id))
        if not ok:
            self._counters["not_for_us"] += 1
        return ok

    def _on_command_long(self, msg: Message, now_s: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7)
        self._command(msg, msg.command, params, now_s, frame=None)

    def _on_command_int(self, msg: Message, now_s: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y),
                  msg.z)
        self._command(msg, msg.command, params, now_s, frame=msg.frame)

    def _on_set_mode(self, msg: Message, now_s: float) -> None:
        if not self._for_us(msg.target_system, None):
            return
        params = (float(msg.base_mode), float(msg.custom_mode))
        self._command(msg, mavlink.MAVLINK_MSG_ID_SET_MODE, params, now_s, frame=None)

    def _command(self, msg: Message, command: int, params: tuple, now_s: float,
                 frame: int | None) -> None:
        self._counters["commands_received"] += 1
        self._cmd_ids[str(command)] += 1
        self._now = now_s
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        key = (*src, command)
        norm = tuple(_param_key(float(p)) for p in params)
        rec = self._recent.get(key)
        if (rec is not None and rec.params == norm and now_s - rec.t_s <= self.config.retry_window_s
                and rec.version == self._version):
            self._counters["commands_deduplicated"] += 1
            self._ack(command, rec.result, src)
            if command in (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_GET_HOME_POSITION,
                           mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                           mavlink.MAV_CMD_GET_MESSAGE_INTERVAL):
                self._reply_request(command, params)  # a read: answer the retry again
            return
        mark = len(self._outbox)
        result = self._execute(command, params, frame)
        self._ack(command, result, src, at=mark)  # the ack first, then e.g. a heartbeat
        if result == ACCEPTED:
            self._reply_request(command, params)
            self._recent[key] = _Recent(norm, now_s, result, self._version)
        if len(self._recent) > 256:
            self._recent = {k: r for k, r in self._recent.items()
                            if now_s - r.t_s <= self.config.retry_window_s}

    def _execute(self, command: int, p: tuple, frame: int | None) -> int:
        if command == mavlink.MAVLINK_MSG_ID_SET_MODE:
            base, custom = int(p[0]), int(p[1])
            if not base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return UNSUPPORTED
            return self._request_mode(self._decode_custom(custom), self._now)
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            if not _finite(*p[:3]) or not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return UNSUPPORTED
            if self._px4:
                name = px4_mode_name(int(p[1]), int(p[2]))
            else:
                name = mavutil.mode_mapping_acm.get(int(p[1]))
            return self._request_mode(name, self._now)
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm_disarm(p[0], p[1])
        if command == mavlink.MAV_CMD_NAV_TAKEOFF:
            relative = frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                 mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
            return self._start_takeoff(p[6], relative=relative or not self._px4)
        if command == mavlink.MAV_CMD_NAV_LAND:
            if not self._armed:
                return ACCEPTED if self._on_ground() else DENIED
            self._set_mode("LAND")
            return ACCEPTED
        if command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            if not self._armed:
                return DENIED
            self._set_mode("RTL")
            return ACCEPTED
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(p[0], p[1])
        if command in (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL):
            ok = _finite(p[0]) and int(p[0]) in self._intervals
            return ACCEPTED if ok else UNSUPPORTED
        if command in (mavlink.MAV_CMD_GET_HOME_POSITION,
                       mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            return ACCEPTED
        return UNSUPPORTED

    def _decode_custom(self, custom: int) -> str | None:
        if self._px4:
            return px4_mode_name((custom >> 16) & 0xFF, (custom >> 24) & 0xFF)
        return mavutil.mode_mapping_acm.get(custom)

    def _arm_disarm(self, p1: float, p2: float) -> int:
        force = p2 == FORCE_DISARM_MAGIC
        if p1 == 1.0:
            if self._armed:
                return ACCEPTED
            if not self._on_ground() and not force:
                return DENIED
            self._set_armed(True)
            return ACCEPTED
        if p1 == 0.0:
            if not self._armed:
                return ACCEPTED
            if not self._on_ground() and not force:
                self._statustext(mavlink.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
                return DENIED
            self._set_armed(False)
            return ACCEPTED
        return DENIED

    def _set_interval(self, msg_id: float, interval_us: float) -> int:
        if not _finite(msg_id, interval_us) or int(msg_id) not in self._intervals:
            return UNSUPPORTED
        mid = int(msg_id)
        if interval_us == -1:
            self._intervals[mid] = None
        elif interval_us == 0:
            self._intervals[mid] = _DEFAULT_INTERVALS[mid]
        elif interval_us > 0:
            self._intervals[mid] = interval_us / 1e6
        else:
            return DENIED
        if self._t is not None:
            self._due[mid] = self._t
        return ACCEPTED

    def _reply_request(self, command: int, p: tuple) -> None:
        if command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            self._queue(self._BUILDERS[int(p[0])](self))
        elif command == mavlink.MAV_CMD_GET_HOME_POSITION:
            self._queue(self._home_position())
        elif command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._queue(self._autopilot_version())
        elif command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            iv = self._intervals.get(int(p[0]))
            self._queue(mavlink.MAVLink_message_interval_message(
                int(p[0]), -1 if iv is None else _iround(iv * 1e6)))

    def _ack(self, command: int, result: int, src: tuple[int, int], at: int | None = None) -> None:
        self._counters["commands_acked"] += 1
        self._counters[f"acks_result_{result}"] += 1
        self._queue(mavlink.MAVLink_command_ack_message(
            command, result, 0, 0, src[0], src[1]))
        if at is not None:
            self._outbox.insert(at, self._outbox.pop())

    # ================================================================ setpoints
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

    def _parse_setpoint(self, msg: Message, now_s: float) -> _Setpoint | None:
        """Honour the type_mask bits (notes: 3527 velocity, 2503 velocity + yaw)."""
        mask = int(msg.type_mask)
        frame = int(msg.coordinate_frame)
        groups = [mask & b for b in (_POS_BITS, _VEL_BITS, _ACC_BITS)]
        if any(g not in (0, b) for g, b in zip(groups, (_POS_BITS, _VEL_BITS, _ACC_BITS),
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
            if not _finite(msg.x, msg.y, msg.z):
                return None
            p = ned_to_enu(np.array([msg.x, msg.y, msg.z], dtype=float))
        if use_vel:
            if not _finite(msg.vx, msg.vy, msg.vz):
                return None
            vn, ve = float(msg.vx), float(msg.vy)
            if frame == mavlink.MAV_FRAME_BODY_NED:  # forward, right -> north, east
                cy, sy = math.cos(self._yaw), math.sin(self._yaw)
                vn, ve = cy * msg.vx - sy * msg.vy, sy * msg.vx + cy * msg.vy
            v = ned_to_enu(np.array([vn, ve, msg.vz], dtype=float))
        yaw = yaw_rate = None
        if not mask & _YAW_IGNORE:
            if not _finite(msg.yaw):
                return None
            yaw = float(wrap_pi(float(msg.yaw)))
        elif not mask & _YAW_RATE_IGNORE:
            if not _finite(msg.yaw_rate):
                return None
            yaw_rate = float(msg.yaw_rate)
        return _Setpoint(now_s, v, p, yaw, yaw_rate)

    # ================================================================ parameters
    def _on_param_request_list(self, msg: Message, now_s: float) -> None:
        if self._for_us(msg.target_system, msg.target_component):
            for i, name in enumerate(self._params):
                self._queue(self._param_value(name, i))

    def _on_param_request_read(self, msg: Message, now_s: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        names = list(self._params)
        if msg.param_index >= 0:
            if msg.param_index >= len(names):
                self._counters["params_unknown"] += 1
                return
            name = names[msg.param_index]
        else:
            name = msg.param_id
        if name not in self._params:
            self._counters["params_unknown"] += 1
            return
        self._queue(self._param_value(name))

    def _on_param_set(self, msg: Message, now_s: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        p = self._params.get(msg.param_id)
        if p is None:
            self._counters["params_unknown"] += 1
            return
        value = float(msg.param_value)
        if p.param_type != mavlink.MAV_PARAM_TYPE_REAL32 and math.isfinite(value):
            value = float(round(value))
        if not (math.isfinite(value) and p.lo <= value <= p.hi):
            self._counters["params_rejected"] += 1  # echo the unchanged value
        else:
            self._params[p.name] = replace(p, value=value)
            self._counters["params_set"] += 1
        self._queue(self._param_value(p.name))

    def _param_value(self, name: str, index: int | None = None) -> Message:
        names = list(self._params)
        p = self._params[name]
        return mavlink.MAVLink_param_value_message(
            name.encode(), p.value, p.param_type, len(names),
            names.index(name) if index is None else index)

    # ================================================================ misc input
    def _on_timesync(self, msg: Message, now_s: float) -> None:
        if msg.tc1 == 0:
            self._queue(mavlink.MAVLink_timesync_message(self._time_ns(now_s), msg.ts1))

    def _on_ping(self, msg: Message, now_s: float) -> None:
        """A ping request (target 0/0) is answered with the same seq and time (MAVSDK
        pings a PX4 vehicle to measure latency)."""
        if msg.target_system == 0 and msg.target_component == 0:
            self._queue(mavlink.MAVLink_ping_message(
                msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))

    def _on_heartbeat(self, msg: Message, now_s: float) -> None:
        self._counters["client_heartbeats"] += 1

    _HANDLERS: ClassVar[dict[str, Callable[[SimulatedAutopilot, Message, float], None]]] = {
        "COMMAND_LONG": _on_command_long,
        "COMMAND_INT": _on_command_int,
        "SET_MODE": _on_set_mode,
        "SET_POSITION_TARGET_LOCAL_NED": _on_setpoint,
        "PARAM_REQUEST_LIST": _on_param_request_list,
        "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_SET": _on_param_set,
        "TIMESYNC": _on_timesync,
        "PING": _on_ping,
        "HEARTBEAT": _on_heartbeat,
    }

    # ================================================================ output
    def _queue(self, msg: Message) -> None:
        self._tx_types[msg.get_type()] += 1
        self._outbox.append(msg)

    def announce(self, text: str, severity: int = mavlink.MAV_SEVERITY_CRITICAL) -> None:
        """Queue a STATUSTEXT from outside the autopilot (e.g. an obstacle contact)."""
        self._statustext(severity, text)

    def _statustext(self, severity: int, text: str) -> None:
        self._queue(mavlink.MAVLink_statustext_message(severity, text.encode()[:50]))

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
        return _iround((self._t - self._boot_s) * 1000.0) & 0xFFFFFFFF

    def _time_us(self) -> int:
        return _iround((self._t - self._boot_s) * 1e6)

    def _time_ns(self, now_s: float) -> int:
        return _iround((now_s - self._boot_s) * 1e9)

    def _geodetic(self, p_enu: np.ndarray) -> tuple[int, int, float]:
        lat, lon, alt = self.config.origin.ned_to_geodetic(enu_to_ned(p_enu))
        return _iround(lat * 1e7), _iround(lon * 1e7), alt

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
        hdg = _iround(math.degrees(self._yaw) * 100.0) % 36000
        rel = _iround((self._state.p_m[2] - self._home[2]) * 1000.0)
        return mavlink.MAVLink_global_position_int_message(
            self._boot_ms(), lat, lon, _iround(alt * 1000.0), rel, *v_cm, hdg)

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
            lat, lon, _iround(alt * 1000.0), float(h[0]), float(h[1]), float(h[2]),
            (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, self._time_us())

    def _gps_global_origin(self) -> Message:
        o = self.config.origin
        return mavlink.MAVLink_gps_global_origin_message(
            _iround(o.lat_deg * 1e7), _iround(o.lon_deg * 1e7),
            _iround(o.alt_m * 1000.0), self._time_us())

    def _extended_sys_state(self) -> Message:
        return mavlink.MAVLink_extended_sys_state_message(
            mavlink.MAV_VTOL_STATE_UNDEFINED, self._landed)

    def _sys_status(self) -> Message:
        return mavlink.MAVLink_sys_status_message(
            _SENSORS, _SENSORS, _SENSORS, 150, 16200, -1, 100, 0, 0, 0, 0, 0, 0)

    def _vfr_hud(self) -> Message:
        v = self._state.v_m_s
        gs = float(np.hypot(v[0], v[1]))
        _, _, alt = self._geodetic(self._state.p_m)
        throttle = 50 if self._armed and not self._on_ground() else 0
        return mavlink.MAVLink_vfr_hud_message(
            gs, gs, _iround(math.degrees(self._yaw)) % 360, throttle, alt, float(v[2]))

    def _gps_raw(self) -> Message:
        lat, lon, alt = self._geodetic(self._state.p_m)
        v = self._state.v_m_s
        gs = float(np.hypot(v[0], v[1]))
        cog = _iround(math.degrees(_yaw_of(v)) * 100.0) % 36000 if gs > 0.1 else 65535
        return mavlink.MAVLink_gps_raw_int_message(
            self._time_us(), mavlink.GPS_FIX_TYPE_3D_FIX, lat, lon, _iround(alt * 1000.0),
            80, 120, min(_iround(gs * 100.0), 65534), cog, 14)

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

    _BUILDERS: ClassVar[dict[int, Callable[[SimulatedAutopilot], Message]]] = {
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
