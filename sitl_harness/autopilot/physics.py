"""Flight physics of the simulated autopilot: one fixed step of the vehicle model.

The vehicle flies through :func:`sitl_harness.models.vehicle.advance`: a first-order
velocity response with an acceleration bound, and in OFFBOARD / GUIDED the mission's
limits (speed bounds, M1, M2) exactly as the offline simulator applies them to the
companion's setpoints (``docs/spec/guidance-math.md``). The autopilot's own modes (hold,
take-off, land, RTL) may stop the vehicle: they use ``v_min = 0`` and no angle-rate
bounds, as a multicopter's position controller does. Disarmed, the vehicle falls
freely to the ground. The attitude is a plausible one (thrust tilted to give the
step's low-passed acceleration), not a dynamic one.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from guidance.frames import enu_to_ned, wrap_pi
from guidance.limits import FlightState
from sitl_harness.autopilot.dialect import GRAVITY_M_S2, LAND, OFFBOARD, RTL, yaw_of
from sitl_harness.autopilot.modes import ModeMixin
from sitl_harness.autopilot.state import Setpoint
from sitl_harness.models.vehicle import VehicleDynamics, VehicleState, advance


class PhysicsMixin(ModeMixin):
    """Advances the vehicle one physics step under the current mode's control."""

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
                return np.array([v[0], v[1], 0.0]), self._dyn_auto, yaw_of(
                    np.array([d[0], d[1], 0.0]))
            xy = k * d
            return np.array([xy[0], xy[1], -self._land_speed()]), self._dyn_auto, None
        return np.zeros(3), self._dyn_auto, None  # hold, brake

    def _follow(self, sp: Setpoint) -> np.ndarray:
        v_ff = sp.v_enu if sp.v_enu is not None else np.zeros(3)
        if sp.p_enu is None:
            return v_ff  # velocity only (the parser keeps no setpoint without either)
        v = v_ff + self.config.position_gain_1_s * (sp.p_enu - self._state.p_m)
        n = float(np.linalg.norm(v))
        v_max = self.config.limits.v_max_m_s
        return v * (v_max / n) if n > v_max else v

    def _setpoint_yaw(self, sp: Setpoint) -> float | None:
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
                yaw_target = yaw_of(new.v_m_s)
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
