"""The daemon's decisions, without I/O: when to stream, hold, (re)enter offboard, stop.

:class:`Supervisor` is a small state machine driven by the asyncio shell once per tick
with what it currently knows (:class:`Inputs`: link status, mode, how old the vehicle
and target data are). It answers with an :class:`Action`. Keeping it pure lets the
failsafes be tested with a virtual clock, and keeps the shell a thin loop.

Phases: ``prime`` (stream setpoints before asking for OFFBOARD / GUIDED: PX4 refuses
the switch without a stream, docs/spec/mavlink-notes.md), ``request_offboard``, ``engage`` (stream
guidance setpoints), ``target_lost`` (zero velocity for ``zero_hold_s``, then the
autopilot's hold mode; back to ``prime`` when target data returns), ``done``.

Failsafes (each ends in a commanded hold or hands the vehicle to the pilot):
target data older than ``target_timeout_s`` -> hold, resume when it returns, and after
``target_lost_grace_s`` more of silence ``target_lost_action`` (``land`` / ``rtl``:
the autopilot's own mode takes the vehicle, the run ends; ``hold``: keep holding); vehicle
heartbeat lost -> stop commanding and report; the pilot switches out of
OFFBOARD / GUIDED -> stop commanding, never fight the pilot; intercept, ``max_time`` or a
signal -> hold and finish; a setpoint refused at the geofence -> the fence action
(hold / land / rtl) and finish.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

from companion.navigation.outcomes import Failsafe, Outcome, geofence_failsafe

__all__ = ["HOLD", "OFFBOARD", "Action", "Inputs", "Mode", "Phase", "Send", "Supervisor"]


class Phase(StrEnum):
    """The supervisor's phases (the log's ``phase``)."""

    PRIME = "prime"
    REQUEST_OFFBOARD = "request_offboard"
    ENGAGE = "engage"
    TARGET_LOST = "target_lost"
    DONE = "done"


class Mode(StrEnum):
    """The normalised flight modes the supervisor asks for (docs/spec/mavlink-notes.md):
    ``offboard`` is PX4 OFFBOARD / ArduPilot GUIDED; ``land`` and ``rtl`` are the
    ``target_lost_action`` and geofence actions besides ``hold``."""

    OFFBOARD = "offboard"
    HOLD = "hold"
    LAND = "land"
    RTL = "rtl"


class Send(StrEnum):
    """What to send this tick: the guidance setpoint or a zero velocity."""

    GUIDANCE = "guidance"
    ZERO = "zero"


OFFBOARD = Mode.OFFBOARD
HOLD = Mode.HOLD


@dataclass(frozen=True)
class Inputs:
    now_s: float
    connected: bool  # vehicle heartbeat seen within the link's timeout
    mode: str  # normalised: "offboard" (PX4 OFFBOARD / ArduPilot GUIDED), "hold", ...
    vehicle_age_s: float  # since the last vehicle telemetry (inf if none)
    target_age_s: float  # since the last target measurement (inf if none)
    intercepted: bool = False
    stop_requested: bool = False  # SIGINT / SIGTERM
    geofence_action: str | None = None  # a step was refused at the fence: hold|land|rtl


@dataclass(frozen=True)
class Action:
    send: Send | None = None  # None: send nothing this tick
    request_mode: str | None = None  # a Mode (the fence / target-lost action) or None
    event: str | None = None  # failsafe / phase change to report (STATUSTEXT + log)
    finished: bool = False


@dataclass
class Supervisor:
    target_timeout_s: float = 1.0
    prime_s: float = 1.2  # PX4 wants ~1 s of stream before OFFBOARD
    zero_hold_s: float = 0.5  # zero-velocity setpoints before switching to hold mode
    mode_retry_s: float = 1.0
    offboard_timeout_s: float = 10.0
    max_time_s: float = math.inf
    target_lost_action: str = Mode.HOLD  # hold | land | rtl (mission link.target_lost_action)
    target_lost_grace_s: float = 10.0  # more silence after target_timeout before it
    phase: Phase = Phase.PRIME
    engaged_at_s: float | None = None  # first entry into engage: the engagement's t = 0
    events: list[tuple[float, str]] = field(default_factory=list)
    _phase_since_s: float | None = None
    _last_mode_request_s: float = -math.inf
    outcome: str | None = None

    def _enter(self, phase: Phase, now_s: float, event: str | None = None) -> str | None:
        self.phase, self._phase_since_s = phase, now_s
        if event:
            self.events.append((now_s, event))
        return event

    def _request(self, mode: str, now_s: float) -> str | None:
        if now_s - self._last_mode_request_s < self.mode_retry_s:
            return None
        self._last_mode_request_s = now_s
        return mode

    def _finish(self, now_s: float, outcome: str, hold: bool) -> Action:
        self.outcome = outcome
        event = self._enter(Phase.DONE, now_s, outcome)
        self._last_mode_request_s = -math.inf
        return Action(send=Send.ZERO if hold else None, request_mode=HOLD if hold else None,
                      event=event, finished=True)

    def engagement_time(self, now_s: float) -> float:
        return 0.0 if self.engaged_at_s is None else now_s - self.engaged_at_s

    def tick(self, inp: Inputs) -> Action:
        now = inp.now_s
        if self._phase_since_s is None:
            self._phase_since_s = now
        if self.phase == Phase.DONE:
            return Action(finished=True)
        if not inp.connected:
            return self._finish(now, Outcome.VEHICLE_LINK_LOST, hold=False)
        if inp.stop_requested:
            return self._finish(now, Outcome.STOPPED_BY_SIGNAL, hold=True)
        if inp.intercepted:
            return self._finish(now, Outcome.INTERCEPTED, hold=True)
        if inp.geofence_action is not None:
            act = self._finish(now, geofence_failsafe(inp.geofence_action), hold=True)
            if inp.geofence_action != HOLD:
                act = Action(send=Send.ZERO, request_mode=inp.geofence_action, event=act.event,
                             finished=True)
            return act
        if self.engaged_at_s is not None and now - self.engaged_at_s >= self.max_time_s:
            return self._finish(now, Outcome.MAX_TIME, hold=True)
        target_fresh = inp.target_age_s <= self.target_timeout_s
        in_phase = now - self._phase_since_s

        if self.phase == Phase.ENGAGE:
            if inp.mode != OFFBOARD:
                return self._finish(now, f"{Outcome.PILOT_OVERRIDE}:{inp.mode}", hold=False)
            if not target_fresh or inp.vehicle_age_s > self.target_timeout_s:
                what = Failsafe.TARGET_LOST if not target_fresh else "vehicle_telemetry_stale"
                ev = self._enter(Phase.TARGET_LOST, now, f"{what}: holding")
                return Action(send=Send.ZERO, event=ev)
            return Action(send=Send.GUIDANCE)

        if self.engaged_at_s is not None and inp.mode not in (OFFBOARD, HOLD):
            # we only ever ask for OFFBOARD / GUIDED or hold: anything else is the pilot
            return self._finish(now, f"{Outcome.PILOT_OVERRIDE}:{inp.mode}", hold=False)

        if self.phase == Phase.TARGET_LOST:
            if target_fresh and inp.vehicle_age_s <= self.target_timeout_s:
                ev = self._enter(Phase.PRIME, now, "target_regained: resuming")
                return Action(send=Send.ZERO, event=ev)
            if (self.target_lost_action != HOLD and not target_fresh
                    and in_phase >= self.target_lost_grace_s):
                # the grace ran out: hand the vehicle to the autopilot's land / RTL
                action = self.target_lost_action
                self.outcome = Outcome(f"target_lost_{action}")
                ev = self._enter(Phase.DONE, now, f"target_lost: {action} after "
                                              f"{self.target_lost_grace_s:g} s grace")
                self._last_mode_request_s = -math.inf
                return Action(request_mode=action, event=ev, finished=True)
            if inp.mode == OFFBOARD:
                if in_phase < self.zero_hold_s:
                    return Action(send=Send.ZERO)
                return Action(send=Send.ZERO, request_mode=self._request(HOLD, now))
            return Action()  # in hold: the autopilot holds, nothing to stream

        if self.phase == Phase.PRIME:
            if not target_fresh:
                return Action(send=Send.ZERO)
            if in_phase >= self.prime_s:
                self._enter(Phase.REQUEST_OFFBOARD, now)
                return Action(send=Send.ZERO, request_mode=self._request(OFFBOARD, now))
            return Action(send=Send.ZERO)

        if self.phase == Phase.REQUEST_OFFBOARD:
            if inp.mode == OFFBOARD:
                first = self.engaged_at_s is None
                if first:
                    self.engaged_at_s = now
                ev = self._enter(Phase.ENGAGE, now, "engaged" if first else "re-engaged")
                return Action(send=Send.GUIDANCE, event=ev)
            if in_phase > self.offboard_timeout_s:
                return self._finish(now, Outcome.OFFBOARD_REFUSED, hold=True)
            return Action(send=Send.ZERO, request_mode=self._request(OFFBOARD, now))
        raise AssertionError(f"unknown phase {self.phase}")
