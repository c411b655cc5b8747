"""Telemetry timestamp ordering: a duplicated or reordered datagram never wins.

A lossy radio or a router can repeat or reorder datagrams; their messages carry an old
``time_boot_ms`` / ``timestamp`` and must not overwrite newer data
(docs/spec/mavlink-notes.md "Target telemetry"). :class:`StampOrder` keeps one message
stream's last stamp; :func:`order_rejection` names the ``rejected`` counter of
docs/spec/cli.md a refusal goes to (a repeat is ``gated``, an older stamp
``invalid_values``).
"""

from __future__ import annotations

__all__ = ["UINT32_MS", "StampOrder", "order_rejection"]

UINT32_MS = 1 << 32  # the range of a uint32 ``time_boot_ms`` (wraps after 49.7 days)


def order_rejection(why: str) -> str:
    """The ``rejected`` reason of a stamp :meth:`StampOrder.check` refused with ``why``."""
    return "gated" if why == "duplicate" else "invalid_values"


class StampOrder:
    """Refuses telemetry whose own timestamp (ms) goes backwards or repeats.

    A duplicated or reordered datagram (a lossy radio, a router) carries an old
    ``time_boot_ms`` / ``timestamp``: it must not overwrite newer data. A timestamp of 0
    means "not stamped" (some sources never stamp) and always passes. ``wrap_ms``
    (2^32 for the uint32 ``time_boot_ms``) compares modulo the counter's range, so the
    49.7-day wrap is a step forward. A source that rebooted starts again from a small
    stamp: after ``RESTART_AFTER`` refused stamps in a row that rise among themselves
    and lie more than ``RESTART_BACK_MS`` behind, the new clock is the reference (a
    flushed burst of stale datagrams is not a restart: it lies just behind).
    """

    RESTART_AFTER = 5
    RESTART_BACK_MS = 10_000

    def __init__(self, wrap_ms: int | None = None) -> None:
        self.wrap_ms = wrap_ms
        self.last_ms: int | None = None
        self._refused: list[int] = []

    def _ahead(self, a: int, b: int) -> int:
        """``a - b``, modulo the counter's range where it wraps (in (-wrap/2, wrap/2])."""
        d = a - b
        if self.wrap_ms is not None:
            d %= self.wrap_ms
            if d > self.wrap_ms // 2:
                d -= self.wrap_ms
        return d

    def check(self, stamp_ms: int) -> str | None:
        """None to accept, else why not ("timestamp went backwards" / "duplicate")."""
        if stamp_ms == 0:
            return None
        if self.last_ms is None or self._ahead(stamp_ms, self.last_ms) > 0:
            self.last_ms, self._refused = stamp_ms, []
            return None
        if self._refused and self._ahead(stamp_ms, self._refused[-1]) <= 0:
            self._refused = []  # not a new clock running: stale data
        self._refused.append(stamp_ms)
        if (len(self._refused) >= self.RESTART_AFTER
                and self._ahead(self.last_ms, self._refused[0]) > self.RESTART_BACK_MS):
            self.last_ms, self._refused = stamp_ms, []  # the source restarted
            return None
        return "duplicate" if stamp_ms == self.last_ms else "timestamp went backwards"
