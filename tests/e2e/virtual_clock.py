"""A lock-step clock for the in-process end-to-end flights (issue 13).

The harness and the companion of an in-process flight (``demo_engagement``,
``demo_fleet_engagement``, ``run_sitl`` with a pymavlink link) share one event loop and
read time only from ``loop.time()``. :class:`VirtualClockLoop` is a selector event loop
whose clock is virtual: while callbacks run it advances by the CPU time this thread
spends (not by the wall time, which a loaded machine stretches at will; and a loop that
polls with zero timeouts, as the daemon does while it waits for a deadline, still sees
time pass) and, when nothing is ready and no socket has data, it jumps straight to the
next timer instead of sleeping. Every
datagram still goes through real loopback UDP sockets and pymavlink, both ways; only
waiting is taken out. A flight then sees the same timing on an idle and on an
overloaded machine (a 50 Hz loop never misses a period because another process had the
CPU); a loaded machine only makes it take longer in wall time.

One exception to "only waiting is taken out": while the daemon's global planner is
planning in its thread (:meth:`companion.daemon.plan_worker.PlanWorker.planning_now`),
the clock runs on real time (the loop waits for its sockets at most ``BUSY_POLL_S`` at a
time and the clock moves by the wall time that passed), so a plan costs the flight what
it would cost on real time instead of arriving seconds of virtual time late.

Only for flights whose every party runs in this loop: a MAVSDK link talks to a
``mavsdk_server`` process and a CLI test to ``parnav`` processes, which run on real time
(the loop would jump ahead of them), so those tests keep ``asyncio.run``.
"""

from __future__ import annotations

import asyncio
import selectors
import time
from collections.abc import Coroutine
from typing import Any, TypeVar

from companion.daemon.plan_worker import PlanWorker

T = TypeVar("T")
BUSY_POLL_S = 0.002  # the longest real wait while another thread works for the flight


class _JumpingSelector:
    """The loop's selector: polls the real one without blocking; when nothing is ready,
    moves the loop's clock on by the timeout the loop asked for (to its next timer)."""

    def __init__(self, selector: selectors.BaseSelector, loop: VirtualClockLoop) -> None:
        self._selector = selector
        self._loop = loop

    def select(self, timeout: float | None = None):
        if PlanWorker.planning_now():  # real time passes while the planner works
            t0 = time.monotonic()
            wait = BUSY_POLL_S if timeout is None else min(timeout, BUSY_POLL_S)
            events = self._selector.select(wait)
            self._loop.advance(time.monotonic() - t0)
            return events
        events = self._selector.select(0)
        if events or timeout == 0:
            return events
        if timeout is None:  # no timer at all: only I/O can wake the loop, wait for it
            return self._selector.select(None)
        # nothing to read (a datagram sent on loopback is queued at the receiver when
        # sendto returns), nothing ready: nobody can act before the next timer
        self._loop.advance(timeout)
        return []

    def __getattr__(self, name: str) -> Any:
        return getattr(self._selector, name)


class VirtualClockLoop(asyncio.SelectorEventLoop):
    """An event loop on a virtual clock (starts at the real monotonic time)."""

    def __init__(self) -> None:
        super().__init__()
        self._jumped = time.monotonic()
        self._cpu0 = time.thread_time()
        self._selector = _JumpingSelector(self._selector, self)  # type: ignore[assignment]

    def time(self) -> float:
        return self._jumped + (time.thread_time() - self._cpu0)

    def advance(self, seconds: float) -> None:
        self._jumped += max(0.0, seconds)


def run_virtual(coro: Coroutine[Any, Any, T], timeout_s: float | None = None) -> T:
    """``asyncio.run(coro)`` on a :class:`VirtualClockLoop`; ``timeout_s`` bounds the
    coroutine in virtual seconds (pytest-timeout bounds the wall time)."""
    if timeout_s is not None:
        coro = asyncio.wait_for(coro, timeout_s)
    with asyncio.Runner(loop_factory=VirtualClockLoop) as runner:
        return runner.run(coro)
