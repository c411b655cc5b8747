"""Contact of the simulated vehicle with the mission's obstacles (the harness's truth).

The autopilot calls ``on_step(t_s, previous_state, new_state)`` after every physics
step (:mod:`sitl_harness.autopilot`); :class:`ContactMonitor` sweeps the vehicle's
body sphere (``vehicles[0].radius``, no safety margin: that is the companion's
business) along the segment with the same occupied-cell map the companion guards
against, so a contact means the body touched an occupied cell. Each new contact is
announced as a STATUSTEXT and counted; the run summary carries ``contacts`` and the
minimum clearance (body surface to the nearest occupied cell).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from obstacles.occupancy import OccupancyMap, mission_map


def occupancy_of(mission: Any) -> OccupancyMap | None:
    """The mission's occupied-cell map (duck-typed ``obstacles`` / ``map``), or None."""
    return mission_map(getattr(mission, "obstacles", ()), getattr(mission, "map", None))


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
            "first_contact_s": self.first_contact_s,
            "min_clearance_m": None if math.isinf(self.min_clearance_m)
            else round(self.min_clearance_m, 4),
        }
