"""Telemetry timestamp ordering: a duplicated, reordered or forged stamp never wins.

A lossy radio or a router can repeat or reorder datagrams; their messages carry an old
``time_boot_ms`` / ``timestamp`` and must not overwrite newer data
(docs/spec/mavlink-notes.md "Target telemetry"). :class:`StampOrder` keeps one message
stream's last stamp; :func:`order_rejection` names the ``rejected`` counter of
docs/spec/cli.md a refusal goes to (a repeat is ``gated``, an older or a too-far-ahead
stamp ``invalid_values``).
"""

from __future__ import annotations

__all__ = ["UINT32_MS", "VEHICLE_MAX_LEAD_MS", "StampOrder", "order_rejection"]

UINT32_MS = 1 << 32  # the range of a uint32 ``time_boot_ms`` (wraps after 49.7 days)
# a stamp may lead the arrival clock by this much (a burst released after a delay): the
# vehicle's stream, whose time_boot_ms and our arrival clock both run at real time
VEHICLE_MAX_LEAD_MS = 2_000


def order_rejection(why: str) -> str:
    """The ``rejected`` reason of a stamp :meth:`StampOrder.check` refused with ``why``."""
    return "gated" if why == "duplicate" else "invalid_values"


class StampOrder:
    """Refuses telemetry whose own timestamp (ms) goes backwards, repeats or (with
    ``max_lead_ms``) jumps ahead of the time that passed.

    * A duplicated or reordered datagram (a lossy radio, a router) carries an old
      ``time_boot_ms`` / ``timestamp``: it must not overwrite newer data.
    * ``zero_unstamped=True`` (the target's streams, as before): a timestamp of 0 means
      "not stamped" (some sources never stamp) and always passes. ``False`` (the
      vehicle's own ``time_boot_ms``, which every autopilot stamps): 0 passes only while
      the stream has never carried another stamp, then it is a stamp like any other,
      so an impostor cannot pass every check by sending 0.
    * ``wrap_ms`` (2^32 for the uint32 ``time_boot_ms``) compares modulo the counter's
      range, so the 49.7-day wrap is a small step forward. A stamp that only "wraps"
      because it lies half the range away is not a free pass either: with
      ``max_lead_ms`` and the arrival time ``now_s`` given to :meth:`check`, a stamp
      more than ``(now_s - last arrival) * 1000 + max_lead_ms`` ahead of the last
      accepted one is refused ("timestamp jumped ahead").
    * Restart (documented case: the source rebooted and starts again from a small
      stamp, or its clock jumped): ``RESTART_AFTER`` refused stamps in a row that rise
      among themselves consistently (with arrival times: each step no larger than the
      time that passed plus ``max_lead_ms``) become the new reference when they lie
      more than ``RESTART_BACK_MS`` behind it (a reboot), or, ahead of it, once they
      span ``RESTART_SPAN_S`` of arrival time (a clock that jumped forward). A flushed
      burst of stale datagrams is not a restart (it lies just behind), and one accepted
      stamp of the running clock in between starts the count again: while the genuine
      stream flows an impostor cannot move the reference forward at all, and must
      out-send it five times in a row to move it back (the position gate of
      :mod:`companion.mavlink.plausibility` still checks what it then sends). Only the
      first and the last refused stamp are kept (bounded memory).
    """

    RESTART_AFTER = 5
    RESTART_BACK_MS = 10_000
    RESTART_SPAN_S = 1.0

    def __init__(self, wrap_ms: int | None = None, *, max_lead_ms: int | None = None,
                 zero_unstamped: bool = True) -> None:
        self.wrap_ms = wrap_ms
        self.zero_unstamped = zero_unstamped
        self.max_lead_ms = max_lead_ms
        self.last_ms: int | None = None
        self._last_arrival_s: float | None = None
        # the refused run: its first and last (stamp, arrival) and its length
        self._run_first: tuple[int, float | None] = (0, None)
        self._run_last: tuple[int, float | None] = (0, None)
        self._run = 0

    def _ahead(self, a: int, b: int) -> int:
        """``a - b``, modulo the counter's range where it wraps (in (-wrap/2, wrap/2])."""
        d = a - b
        if self.wrap_ms is not None:
            d %= self.wrap_ms
            if d > self.wrap_ms // 2:
                d -= self.wrap_ms
        return d

    def _lead_bound(self, since_s: float | None, now_s: float | None) -> float | None:
        """How far (ms) a stamp may step ahead, or None for no bound."""
        if self.max_lead_ms is None or since_s is None or now_s is None:
            return None
        return max(0.0, now_s - since_s) * 1000.0 + self.max_lead_ms

    def _take(self, stamp_ms: int, now_s: float | None) -> None:
        self.last_ms, self._last_arrival_s, self._run = stamp_ms, now_s, 0

    def check(self, stamp_ms: int, now_s: float | None = None) -> str | None:
        """None to accept, else why not ("timestamp went backwards" / "duplicate" /
        "timestamp jumped ahead"). ``now_s`` is the arrival time (the caller's clock)."""
        if stamp_ms == 0 and (self.zero_unstamped or self.last_ms is None):
            return None  # not stamped (a source that never stamps)
        if self.last_ms is None:
            self._take(stamp_ms, now_s)
            return None
        step = self._ahead(stamp_ms, self.last_ms)
        bound = self._lead_bound(self._last_arrival_s, now_s)
        if step > 0 and (bound is None or step <= bound):
            self._take(stamp_ms, now_s)
            return None
        why = ("timestamp jumped ahead" if step > 0 else
               "duplicate" if step == 0 else "timestamp went backwards")
        if self._restarted(stamp_ms, now_s):
            self._take(stamp_ms, now_s)  # the source restarted
            return None
        return why

    def _restarted(self, stamp_ms: int, now_s: float | None) -> bool:
        """Count a refused stamp towards a restart; True when the new clock wins."""
        if self._run:
            prev_ms, prev_s = self._run_last
            step = self._ahead(stamp_ms, prev_ms)
            bound = self._lead_bound(prev_s, now_s)
            if step <= 0 or (bound is not None and step > bound):
                self._run = 0  # not a new clock running: stale or scattered data
        if not self._run:
            self._run_first = (stamp_ms, now_s)
        self._run_last = (stamp_ms, now_s)
        self._run += 1
        if self._run < self.RESTART_AFTER:
            return False
        assert self.last_ms is not None
        first_ms, first_s = self._run_first
        behind = self._ahead(self.last_ms, first_ms)
        if behind > self.RESTART_BACK_MS:
            return True  # a reboot
        return (behind < 0 and first_s is not None and now_s is not None
                and now_s - first_s >= self.RESTART_SPAN_S)  # a clock that jumped ahead
