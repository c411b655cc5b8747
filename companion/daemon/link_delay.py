"""What the link adds to the collision guard's stop time, as measured while flying.

TIMESYNC measures the link's round trip and, from unanswered requests, its loss
(docs/spec/mavlink-notes.md). The vehicle is half a round trip further than its
telemetry says and a setpoint acts half a round trip after it is sent; on a lossy link
the autopilot holds the last setpoint through a run of lost ones. :class:`LinkDelay`
turns each step's measurement into the guard's extra stop time, an input of the step
(:func:`companion.navigation.step.nav_step` ``extra_stop_s``); the guard's configuration
is never changed. Without it, the fault matrix's wall at 300 ms latency was touched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.link.interface import VehicleStatus
from companion.mavlink.timesync import RTT_MAX_S

__all__ = ["MAX_LOSS_ASSUMED", "SETPOINT_GAP_RISK", "LinkDelay"]

SETPOINT_GAP_RISK = 1e-3  # the guard's stop time covers runs of lost setpoints this likely
MAX_LOSS_ASSUMED = 0.7  # beyond this the gap estimate is capped (0.7**20 ~ 1e-3)


@dataclass
class LinkDelay:
    """The link's share of the stop time for a loop of period ``period_s``.

    ``rtt_max_s``: the largest round trip used so far (``link.rtt_ms_max`` of
    ``parnav run --json``), None until one was."""

    period_s: float
    rtt_max_s: float | None = None

    def extra_stop_s(self, status: VehicleStatus) -> float:
        """The round trip plus the longest run of lost setpoints to expect, ``n``
        periods with ``loss**n <= SETPOINT_GAP_RISK``; 0 while nothing is measured.
        TIMESYNC requests lost or answered later than ``RTT_MAX_S`` with none in time:
        the round trip is taken as ``RTT_MAX_S``."""
        if status.link_rtt_s is None and status.link_loss is None:
            return 0.0
        rtt = RTT_MAX_S if status.link_rtt_s is None else status.link_rtt_s
        self.rtt_max_s = max(self.rtt_max_s or 0.0, rtt)
        loss = min(status.link_loss or 0.0, MAX_LOSS_ASSUMED)
        gap = (math.ceil(math.log(SETPOINT_GAP_RISK) / math.log(loss)) * self.period_s
               if loss > 0.0 else 0.0)
        return rtt + gap
