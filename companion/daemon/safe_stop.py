"""The safety invariant, in one place: the companion never stops commanding a vehicle
without first commanding its hold, unless the pilot took over (docs/safety.md).

Every ending goes through :class:`SafeStop`: the supervisor's (intercept, ``max_time``,
a signal, a failsafe: :meth:`SafeStop.command` with the hold, fence or lost action),
a failed take-off (disarm on the ground, else hold) and an exception anywhere after the
vehicle connected (the engagement loop, the oracle, a log write, a link method; a
cancelled task): :meth:`SafeStop.ensure` runs when the run ends however it ended and
commands the hold if nothing was commanded yet. The endings that command nothing are
:data:`HANDS_OFF`: the vehicle link is gone, or the pilot's mode was confirmed (any but
the autopilot's hold), or nothing was ever connected.

Bounded: one stop command is a zero-velocity setpoint and the mode request, whose
answer is awaited at most ``STOP_TIMEOUT_S`` per attempt, ``STOP_ATTEMPTS`` attempts
(the link retries its COMMAND_LONG within each); a disarm waits ``DISARM_TIMEOUT_S``.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable

import numpy as np

from companion.daemon.supervisor import Mode
from companion.link.interface import VehicleLink
from companion.navigation.outcomes import Outcome

__all__ = ["DISARM_TIMEOUT_S", "HANDS_OFF", "STOP_ATTEMPTS", "STOP_TIMEOUT_S", "SafeStop",
           "hands_off", "request_mode"]

STOP_TIMEOUT_S = 3.0  # one attempt's wait for the autopilot's answer
STOP_ATTEMPTS = 2
DISARM_TIMEOUT_S = 5.0
# the outcomes after which the vehicle is not the companion's to command
HANDS_OFF: tuple[str, ...] = (Outcome.VEHICLE_LINK_LOST, Outcome.CONNECT_FAILED,
                              Outcome.NOT_STARTED)


def hands_off(outcome: str) -> bool:
    """No command at this ending: the link is gone, or the pilot's mode is confirmed."""
    if outcome in HANDS_OFF:
        return True
    return (outcome.startswith(f"{Outcome.PILOT_OVERRIDE}:")
            and outcome != f"{Outcome.PILOT_OVERRIDE}:{Mode.HOLD}")


async def request_mode(vehicle: VehicleLink, mode: str, timeout_s: float) -> None:
    """Ask the vehicle for one of the supervisor's modes; raises as the link does."""
    if mode == Mode.OFFBOARD:
        await vehicle.start_offboard(timeout_s)
    elif mode == Mode.HOLD:
        await vehicle.hold(timeout_s)
    elif mode == Mode.LAND:
        await vehicle.land(timeout_s)
    elif mode == Mode.RTL:
        await vehicle.rtl(timeout_s)
    else:
        raise ValueError(f"unknown mode {mode!r}")


class SafeStop:
    """The last command of a run (see the module doc).

    ``report(text, severity)`` is the run's event sink (log record and STATUSTEXT).
    ``owns``: the companion has commanded the vehicle (armed it, asked for OFFBOARD, or
    seen it in OFFBOARD); an exception before that commands nothing."""

    def __init__(self, vehicle: VehicleLink, report: Callable[[str, int], None],
                 timeout_s: float = STOP_TIMEOUT_S, attempts: int = STOP_ATTEMPTS) -> None:
        self.vehicle, self.report = vehicle, report
        self.timeout_s, self.attempts = timeout_s, max(1, attempts)
        self.owns = False
        self.commanded: str | None = None  # what the end commanded (a mode, "disarm")
        self.accepted = False  # the autopilot confirmed it

    def _zero(self) -> None:
        with contextlib.suppress(Exception):
            self.vehicle.send_velocity_ned(np.zeros(3))

    async def command(self, mode: str) -> bool:
        """Zero velocity, then ``mode``; whether the autopilot took it (bounded)."""
        self.commanded = mode
        for attempt in range(self.attempts):
            self._zero()
            try:
                await asyncio.wait_for(request_mode(self.vehicle, mode, self.timeout_s),
                                       self.timeout_s + 0.5)
            except Exception as exc:
                self.report(f"stop: {mode} not accepted ({attempt + 1}/{self.attempts}): "
                            f"{exc}", 4)
                continue
            self.accepted = True
            return True
        return False

    async def disarm(self) -> bool:
        """Disarm a vehicle on the ground (the take-off failed); False if it did not."""
        self.commanded = "disarm"
        try:
            await asyncio.wait_for(self.vehicle.disarm(DISARM_TIMEOUT_S), DISARM_TIMEOUT_S + 0.5)
        except Exception as exc:
            self.report(f"stop: disarm not accepted: {exc}", 3)
            return False
        self.accepted = True
        return True

    def settled(self, what: str) -> None:
        """Nothing to command at this ending (e.g. the vehicle never armed)."""
        self.commanded = what

    async def ensure(self, outcome: str) -> None:
        """The invariant at the end of every run: the hold, unless something was
        already commanded, the ending is hands-off, or the companion never commanded
        the vehicle. Never raises."""
        if self.commanded is not None or hands_off(outcome):
            return
        with contextlib.suppress(Exception):
            if not self.owns and self.vehicle.status.mode != Mode.OFFBOARD:
                return
        try:
            await self.command(Mode.HOLD)
        except Exception as exc:  # command() does not raise; belt and braces
            self.report(f"stop: hold failed: {exc}", 3)
