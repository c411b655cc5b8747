"""The state every part of the simulated autopilot shares (:class:`AutopilotState`).

It holds the vehicle (ENU, z up), the flight mode and arming, the take-off / landing
phase, the last offboard setpoint and its stream, the command de-duplication record,
the clock, the telemetry schedule, the outbox and the counters, and offers the
read-only view of them (the public properties of
:class:`~sitl_harness.autopilot.SimulatedAutopilot`) and the few helpers every part
uses (queueing a message, a STATUSTEXT, a parameter value, "is this for us?").

The behaviour lives in the mixins built on it: ``telemetry``, ``modes``, ``physics``,
``commands``, ``setpoints`` and ``parameters`` (see ``sitl_harness.autopilot``).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

from guidance.frames import direction, enu_to_ned, wrap_pi
from guidance.limits import RateLimits
from sitl_harness.autopilot.config import AutopilotConfig
from sitl_harness.autopilot.dialect import (
    APM_NUMBER,
    APM_SIMULATED,
    DEFAULT_INTERVALS,
    HOLD_MODE,
    LANDED_STATE_NAMES,
    PX4_SIMULATED,
    default_params,
    px4_custom_mode,
    yaw_of,
)
from sitl_harness.models.vehicle import VehicleDynamics, VehicleState

StepHook = Callable[[float, VehicleState, VehicleState], None]
# on_setpoint(t_s, state, v_enu | None, p_enu | None): every accepted offboard setpoint
SetpointHook = Callable[[float, VehicleState, "np.ndarray | None", "np.ndarray | None"], None]


@dataclass(frozen=True)
class Setpoint:
    """One accepted SET_POSITION_TARGET_LOCAL_NED, in ENU."""

    t_s: float  # when it arrived
    v_enu: np.ndarray | None  # velocity (or feed-forward with a position)
    p_enu: np.ndarray | None  # position target
    yaw_rad: float | None  # NED yaw target
    yaw_rate_rad_s: float | None


@dataclass
class RecentCommand:
    """An accepted command, kept to recognise a client's retry of it."""

    params: tuple[float | str, ...]
    t_s: float
    result: int
    version: int


class AutopilotState:
    """The simulated flight controller's state and its read-only view."""

    def __init__(self, initial_state: VehicleState, config: AutopilotConfig | None = None, *,
                 start: str = "air", on_step: StepHook | None = None,
                 on_setpoint: SetpointHook | None = None) -> None:
        if start not in ("air", "ground"):
            raise ValueError(f"start must be 'air' or 'ground', got {start!r}")
        self.config = c = config or AutopilotConfig()
        self._on_step = on_step
        self._on_setpoint_hook = on_setpoint
        self._px4 = c.dialect == "px4"
        self._modes = PX4_SIMULATED if self._px4 else APM_SIMULATED
        self._params = default_params(c.dialect)
        lim = c.limits
        self._dyn_follow = VehicleDynamics(lim, c.time_constant_s, c.max_accel_m_s2)
        self._dyn_auto = VehicleDynamics(RateLimits(0.0, lim.v_max_m_s), c.time_constant_s,
                                         c.max_accel_m_s2)

        p = np.asarray(initial_state.p_m, dtype=float).copy()
        f = initial_state.flight
        if start == "ground":
            p[2] = c.ground_z_m
        self._state = VehicleState(p, np.zeros(3), replace(f, v_m_s=0.0))  # hovering
        self._yaw = yaw_of(direction(0.0, f.varpi_rad))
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
        self._setpoint: Setpoint | None = None
        self._stream_start_s: float | None = None  # first setpoint of the current stream
        self._stream_last_s: float | None = None
        self._guided_sp_s: float | None = None  # ArduPilot: last setpoint taken in GUIDED
        self._guided_stopped = False
        self._engaged_at_s: float | None = None
        self._now = 0.0  # arrival time of the message being handled
        self._version = 0  # bumped on every arm / mode change (retry de-duplication)
        self._recent: dict[tuple[int, int, int], RecentCommand] = {}

        self._t: float | None = None  # physics time
        self._boot_s: float | None = None
        self._intervals = dict(DEFAULT_INTERVALS)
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
        return px4_custom_mode(self._mode) if self._px4 else APM_NUMBER[self._mode]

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
        c: dict[str, Any] = dict(self._counters)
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

    def announce(self, text: str, severity: int = mavlink.MAV_SEVERITY_CRITICAL) -> None:
        """Queue a STATUSTEXT from outside the autopilot (e.g. an obstacle contact)."""
        self._statustext(severity, text)

    # ================================================================ shared helpers
    def _clock(self, now_s: float) -> float:
        """Start the clock at the first message or tick; the physics time."""
        if self._t is None:
            self._t = self._boot_s = float(now_s)
        return self._t

    def _clock_times(self) -> tuple[float, float]:
        """(physics time, boot time), once the clock has started (every message and tick
        starts it, so telemetry is never built before)."""
        assert self._t is not None and self._boot_s is not None, "clock not started"
        return self._t, self._boot_s

    def _on_ground(self) -> bool:
        return self._state.p_m[2] <= self.config.ground_z_m + 1e-6

    def _param(self, name: str) -> float:
        return self._params[name].value

    def _for_us(self, target_system: int, target_component: int | None) -> bool:
        c = self.config
        ok = target_system in (0, c.system_id) and (
            target_component is None or target_component in (0, c.component_id))
        if not ok:
            self._counters["not_for_us"] += 1
        return ok

    def _queue(self, msg: Message) -> None:
        self._tx_types[msg.get_type()] += 1
        self._outbox.append(msg)

    def _statustext(self, severity: int, text: str) -> None:
        self._queue(mavlink.MAVLink_statustext_message(severity, text.encode()[:50]))

