"""The vehicle link's round trip and loss, measured with TIMESYNC (sans-I/O).

docs/spec/mavlink-notes.md: PX4 and ArduPilot answer a TIMESYNC request (``tc1 = 0``,
``ts1`` = our clock in ns) with ``tc1`` = their clock and our ``ts1`` echoed. The
collision guard adds the link's round trip to its stop time, so the round trip
reported is the largest of the last :data:`RTT_WINDOW` (conservative); a request not
answered within :data:`RTT_MAX_S` is lost, and the share of lost requests among the
last :data:`LOSS_WINDOW` gives the link's one-way loss.
"""

from __future__ import annotations

import math
from collections import deque

__all__ = ["LOSS_WINDOW", "RTT_MAX_S", "RTT_WINDOW", "TIMESYNC_PERIOD_S", "RoundTripMeter"]

TIMESYNC_PERIOD_S = 1.0
RTT_WINDOW = 10  # the round trip reported is the largest of the last 10 (conservative)
RTT_MAX_S = 3.0  # a reply later than this is not a round trip of this link (lost)
LOSS_WINDOW = 20  # round-trip loss: the share of the last 20 requests not answered
MIN_RESOLVED = 5  # no loss figure before this many requests were answered or lost


class RoundTripMeter:
    """Our TIMESYNC requests and the answers to them; times are the caller's ``now_s``."""

    def __init__(self, now_s: float) -> None:
        self.next_request_s = float(now_s)
        self._sent: dict[int, float] = {}  # our ts1 (ns) -> when sent
        self._rtt_samples: deque[float] = deque(maxlen=RTT_WINDOW)
        self._answered: deque[bool] = deque(maxlen=LOSS_WINDOW)

    def request(self, now_s: float) -> int:
        """The ``ts1`` of a request sent now; requests older than RTT_MAX_S are lost."""
        ts1 = round(now_s * 1e9)
        self._sent[ts1] = now_s
        for old in [k for k, t in self._sent.items() if now_s - t > RTT_MAX_S]:
            del self._sent[old]
            self._answered.append(False)
        self.next_request_s = now_s + TIMESYNC_PERIOD_S
        return ts1

    def on_timesync(self, tc1: int, ts1: int, now_s: float) -> None:
        """A reply (``tc1 != 0``) to one of our requests gives a round trip; requests
        from the vehicle and replies to requests we did not send are not used."""
        sent = self._sent.pop(int(ts1), None) if tc1 != 0 else None
        if sent is None:
            return
        rtt = now_s - sent
        if 0.0 <= rtt <= RTT_MAX_S:
            self._rtt_samples.append(rtt)
            self._answered.append(True)
        else:
            self._answered.append(False)  # too late to be of use: lost

    @property
    def rtt_s(self) -> float | None:
        """The largest round trip of the last RTT_WINDOW exchanges, s; None before one."""
        return max(self._rtt_samples) if self._rtt_samples else None

    @property
    def loss(self) -> float | None:
        """The one-way packet loss implied by the requests of the last LOSS_WINDOW that
        were not answered within RTT_MAX_S (a round trip crosses the link twice:
        ``1 - sqrt(1 - round_trip_loss)``); None before MIN_RESOLVED were resolved."""
        n = len(self._answered)
        if n < MIN_RESOLVED:
            return None
        round_trip = 1.0 - sum(self._answered) / n
        return 1.0 - math.sqrt(max(0.0, 1.0 - round_trip))
