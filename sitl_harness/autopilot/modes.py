"""Flight modes and arming of the simulated autopilot (``docs/spec/mavlink-notes.md``
"Modes", "Offboard / guided velocity control", "Heartbeat").

Mode requests (PX4 OFFBOARD only after setpoints have streamed at more than 2 Hz for
about a second; TAKEOFF through :meth:`ModeMixin._start_takeoff`), the autonomous changes
(PX4 leaves OFFBOARD for hold after ``COM_OF_LOSS_T`` without setpoints, ArduPilot GUIDED
stops after ``GUID_TIMEOUT``; take-off ends in hold; touchdown disarms after the disarm
delay), the landed state, and the heartbeat sent at once after every arm or mode change.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_harness.autopilot.dialect import (
    ACCEPTED,
    DENIED,
    HOLD_MODE,
    LAND,
    OFFBOARD,
    RTL,
    TAKEOFF,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
)
from sitl_harness.autopilot.telemetry import TelemetryMixin


class ModeMixin(TelemetryMixin):
    """Mode switching, arming, take-off and the landed-state machine."""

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
