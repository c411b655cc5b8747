"""Contact of the simulated vehicle with the mission's obstacles (the harness's truth).

The autopilot calls ``on_step(t_s, previous_state, new_state)`` after every physics
step (:mod:`sitl_harness.autopilot`); :class:`ContactMonitor` sweeps the vehicle's
body sphere (``vehicles[0].radius``, no safety margin: that is the companion's
business) along the segment with the same occupied-cell map the companion guards
against, so a contact means the body touched an occupied cell. Each new contact is
announced as a STATUSTEXT and counted; the run summary carries ``contacts`` and the
minimum clearance (body surface to the nearest occupied cell).

It also judges every offboard setpoint from the vehicle's side, with the true state it
arrived in (the companion only knows a delayed, lossy copy): a velocity setpoint is
*into an occupied cell* when holding it for one setpoint period (the time since the
previous setpoint, clipped to [SETPOINT_PERIOD_MIN_S, SETPOINT_PERIOD_MAX_S]) sweeps the
body sphere into one; a position setpoint when the straight path to it does. Counted
in ``setpoints_into_occupied`` (the fault matrix requires 0).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from obstacles.occupancy import OccupancyMap, mission_map


def occupancy_of(mission: Any) -> OccupancyMap | None:
    """The mission's occupied-cell map (duck-typed ``obstacles`` / ``map``), or None."""
    return mission_map(getattr(mission, "obstacles", ()), getattr(mission, "map", None))


SETPOINT_PERIOD_MIN_S = 0.02
SETPOINT_PERIOD_MAX_S = 0.5


class ContactMonitor:
    """Counts body contacts along every flown segment; ``announce(text)`` on each."""

    def __init__(self, occupancy: OccupancyMap, radius_m: float,
                 announce: Callable[[str], None] | None = None) -> None:
        self.map = occupancy
        self.radius_m = float(radius_m)
        self.announce = announce
        self.contacts = 0
        self.contact_steps = 0
        self.first_contact_s: float | None = None
        self.min_clearance_m = math.inf
        self._touching = False
        self._steps = 0
        self.setpoints_checked = 0
        self.setpoints_into_occupied = 0
        self._last_setpoint_s: float | None = None

    def on_setpoint(self, t_s: float, state: Any, v_enu: Any, p_enu: Any) -> None:
        """Judge one accepted setpoint from the true ``state`` it arrived in."""
        period = (SETPOINT_PERIOD_MAX_S if self._last_setpoint_s is None
                  else t_s - self._last_setpoint_s)
        period = min(max(period, SETPOINT_PERIOD_MIN_S), SETPOINT_PERIOD_MAX_S)
        self._last_setpoint_s = t_s
        start = state.p_m
        end = p_enu if p_enu is not None else start + v_enu * period
        self.setpoints_checked += 1
        if self.map.sweep_hits(start, end, self.radius_m):
            self.setpoints_into_occupied += 1

    def on_step(self, t_s: float, prev: Any, new: Any) -> None:
        hit = self.map.sweep_hits(prev.p_m, new.p_m, self.radius_m)
        if hit:
            self.contact_steps += 1
            if not self._touching:
                self.contacts += 1
                if self.first_contact_s is None:
                    self.first_contact_s = t_s
                if self.announce is not None:
                    self.announce(f"Contact with obstacle #{self.contacts}")
        self._touching = hit
        self._steps += 1
        if hit:
            self.min_clearance_m = 0.0
        elif self._steps % 5 == 1 or self.min_clearance_m < 5.0 * self.radius_m + 5.0:
            # the clearance query costs as much as the sweep: every 5th step far away
            c = self.map.clearance_m(new.p_m) - self.radius_m
            self.min_clearance_m = min(self.min_clearance_m, max(c, 0.0))

    def summary(self) -> dict[str, Any]:
        return {
            "contacts": self.contacts,
            "contact_steps": self.contact_steps,
            "setpoints_checked": self.setpoints_checked,
            "setpoints_into_occupied": self.setpoints_into_occupied,
            "first_contact_s": self.first_contact_s,
            "min_clearance_m": None if math.isinf(self.min_clearance_m)
            else round(self.min_clearance_m, 4),
        }
