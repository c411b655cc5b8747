"""Stopping a campaign early: a flag the backends poll, set by SIGINT / SIGTERM.

A campaign is stopped by setting a :class:`StopFlag`: the backends check it between
chunks (and the local pool's wait polls it every :data:`POLL_S`), the lockstep engine
between steps (:func:`companion.campaign.lockstep.fly_batch`); what was finished so
far is returned as a partial :class:`~companion.campaign.result.CampaignResult`.
:func:`stop_on_signals` sets the flag from SIGINT and SIGTERM (``parnav campaign``):
while a chunk runs in this process (``--workers 1``) the handler also raises
:class:`CampaignStopped`, so a long one-engagement run is cut short at once, not
after it ends. The exit codes (``docs/campaigns.md``): 128 + the signal's number,
130 for SIGINT and 143 for SIGTERM.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType

__all__ = ["POLL_S", "STOP_SIGNALS", "CampaignStopped", "StopFlag", "stop_on_signals"]

POLL_S = 0.1  # the longest the local pool's loop waits before it looks at the flag again
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class CampaignStopped(Exception):
    """Raised inside this process's chunk when the campaign is stopped; the backends
    catch it and return the partial result."""

    def __init__(self, signum: int | None = None) -> None:
        super().__init__("campaign stopped" if signum is None
                         else f"campaign stopped by {signal.Signals(signum).name}")
        self.signum = signum


class StopFlag:
    """Set once (by a signal or by the caller); callable: ``flag()`` is True once set."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self.signum: int | None = None  # the signal that set it, None: set by a caller
        self._raising = False

    def __call__(self) -> bool:
        return self._event.is_set()

    def set(self, signum: int | None = None) -> None:
        if not self._event.is_set():
            self.signum = signum
            self._event.set()

    @contextlib.contextmanager
    def raising(self) -> Iterator[None]:
        """While inside: a stopping signal raises :class:`CampaignStopped` at once (the
        chunk in this process is abandoned); outside, it only sets the flag."""
        if self():
            raise CampaignStopped(self.signum)
        self._raising = True
        try:
            yield
        finally:
            self._raising = False

    def handle(self, signum: int, _frame: FrameType | None = None) -> None:
        """The signal handler: set the flag; raise when :meth:`raising`."""
        self.set(signum)
        if self._raising:
            self._raising = False  # once: the backend's clean-up is not interrupted
            raise CampaignStopped(signum)


@contextlib.contextmanager
def stop_on_signals(flag: StopFlag) -> Iterator[StopFlag]:
    """SIGINT and SIGTERM set ``flag`` while inside (the previous handlers come back on
    exit). Outside the main thread signals cannot be handled: nothing is installed."""
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return
    previous = {s: signal.signal(s, flag.handle) for s in STOP_SIGNALS}
    try:
        yield flag
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
