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
signal -> hold and finish; a setpoint refused at the geofence (or the vehicle measured
outside it after having been inside) -> the fence action (hold / land / rtl) and finish.

No target yet: before the first engagement, target data missing (never received, or
stale) for ``target_timeout_s`` -> one "waiting for target data" event (STATUSTEXT);
for ``no_target_timeout_s`` (``NO_TARGET_TIMEOUT_S``: the mission's
``target_timeout + target_lost_grace``, 11 s by default, see
:meth:`Supervisor.for_link`) -> "no_target" and ``target_lost_action`` (hold: zero
velocity and the hold mode), the run ends with outcome ``no_target``.

Pilot override is confirmed, never taken from one heartbeat (a spoofed one claimed
HOLD, issue 14): after the engagement began, a mode the companion did not ask for must
be seen on at least ``OVERRIDE_CONFIRM_TICKS`` consecutive ticks spanning at least
``override_confirm_s`` (``OVERRIDE_CONFIRM_S`` = 1.2 s, longer than the 1 s between
two heartbeats of PX4 and ArduPilot, so a single forged heartbeat is contradicted by
the vehicle's next genuine one before it counts). Meanwhile no guidance goes out, only
a zero velocity every ``keepalive_s`` (0.4 s, above the 2 Hz stream PX4 needs to stay
in OFFBOARD, and few enough not to load a vehicle the pilot now flies), no mode is
requested, and a stop, ``max_time`` or a fence hit waits (at most the confirmation) for
the answer. The mode flips back -> the engagement resumes; confirmed -> the run ends
with ``pilot_override:<mode>``, without a command unless the mode is the autopilot's
hold, which the end commands again (a hold request is never a fight).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

from companion.navigation.outcomes import Failsafe, Outcome, geofence_failsafe

__all__ = ["HOLD", "KEEPALIVE_S", "NO_TARGET_TIMEOUT_S", "OFFBOARD", "OVERRIDE_CONFIRM_S",
           "OVERRIDE_CONFIRM_TICKS", "Action", "Inputs", "Mode", "Phase", "Send", "Supervisor"]

OVERRIDE_CONFIRM_S = 1.2  # a foreign mode must last this long (> one heartbeat period)
OVERRIDE_CONFIRM_TICKS = 2  # ... and be seen on this many consecutive ticks
KEEPALIVE_S = 0.4  # zero velocity this often while a mode change is being confirmed
NO_TARGET_TIMEOUT_S = 11.0  # the default target_timeout (1 s) + target_lost_grace (10 s)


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
    no_target_timeout_s: float = NO_TARGET_TIMEOUT_S  # no target data before engaging
    override_confirm_s: float = OVERRIDE_CONFIRM_S
    keepalive_s: float = KEEPALIVE_S
    phase: Phase = Phase.PRIME
    engaged_at_s: float | None = None  # first entry into engage: the engagement's t = 0
    events: list[tuple[float, str]] = field(default_factory=list)
    _phase_since_s: float | None = None
    _last_mode_request_s: float = -math.inf
    _target_seen_s: float | None = None  # the last tick with fresh target data (or start)
    _waiting_told: bool = False
    _foreign: str | None = None  # a mode not asked for, being confirmed
    _foreign_since_s: float = 0.0
    _foreign_ticks: int = 0
    _keepalive_s: float = 0.0
    outcome: str | None = None

    @classmethod
    def for_link(cls, target_timeout_s: float, target_lost_grace_s: float,
                 target_lost_action: str, max_time_s: float) -> Supervisor:
        """The supervisor of a mission's ``link`` keys; the no-target timeout is
        ``target_timeout + target_lost_grace`` (docs/spec/mission-format.md)."""
        return cls(target_timeout_s=target_timeout_s, max_time_s=max_time_s,
                   target_lost_action=target_lost_action,
                   target_lost_grace_s=target_lost_grace_s,
                   no_target_timeout_s=target_timeout_s + target_lost_grace_s)

    def _enter(self, phase: Phase, now_s: float, event: str | None = None) -> str | None:
        self.phase, self._phase_since_s = phase, now_s
        if event:
            self.events.append((now_s, event))
        return event

    def _event(self, now_s: float, event: str) -> str:
        self.events.append((now_s, event))
        return event

    def _request(self, mode: str, now_s: float) -> str | None:
        if now_s - self._last_mode_request_s < self.mode_retry_s:
            return None
        self._last_mode_request_s = now_s
        return mode

    def _finish(self, now_s: float, outcome: str, hold: bool, *, mode: str = HOLD,
                event: str | None = None) -> Action:
        """End the run; ``hold``: a zero velocity and the request of ``mode`` (the
        autopilot's hold, or the configured fence / lost action)."""
        self.outcome = outcome
        ev = self._enter(Phase.DONE, now_s, event or outcome)
        self._last_mode_request_s = -math.inf
        return Action(send=Send.ZERO if hold else None, request_mode=mode if hold else None,
                      event=ev, finished=True)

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
        foreign = self._confirm_mode(inp)
        if foreign is not None:
            return foreign
        if inp.stop_requested:
            return self._finish(now, Outcome.STOPPED_BY_SIGNAL, hold=True)
        if inp.intercepted:
            return self._finish(now, Outcome.INTERCEPTED, hold=True)
        if inp.geofence_action is not None:
            return self._finish(now, geofence_failsafe(inp.geofence_action), hold=True,
                                mode=inp.geofence_action)
        if self.engaged_at_s is not None and now - self.engaged_at_s >= self.max_time_s:
            return self._finish(now, Outcome.MAX_TIME, hold=True)
        target_fresh = inp.target_age_s <= self.target_timeout_s
        waiting = self._no_target(inp, target_fresh)
        if waiting is not None:
            return waiting
        return self._phase_tick(inp, target_fresh, now - self._phase_since_s)

    def _confirm_mode(self, inp: Inputs) -> Action | None:
        """A mode the companion did not ask for, after the engagement began: None if
        there is none (or it went away: resume); else this tick's action while it is
        confirmed, or the end once it is (see the module doc)."""
        now, mode = inp.now_s, inp.mode
        asked = (OFFBOARD,) if self.phase == Phase.ENGAGE else (OFFBOARD, HOLD)
        if self.engaged_at_s is None or mode in asked:
            if self._foreign is not None:
                self._foreign = None
                return Action(send=Send.ZERO, event=self._event(
                    now, f"mode {mode} again: not a pilot override, resuming"))
            return None
        if mode != self._foreign:
            self._foreign, self._foreign_since_s, self._foreign_ticks = mode, now, 1
            self._keepalive_s = now
            return Action(event=self._event(now, f"mode {mode} seen: confirming"))
        self._foreign_ticks += 1
        if (self._foreign_ticks >= OVERRIDE_CONFIRM_TICKS
                and now - self._foreign_since_s >= self.override_confirm_s):
            # the autopilot's hold: commanding it again is no fight and covers a vehicle
            # still in OFFBOARD; any other mode is the pilot's: hands off
            return self._finish(now, f"{Outcome.PILOT_OVERRIDE}:{mode}", hold=mode == HOLD)
        if now - self._keepalive_s >= self.keepalive_s:
            self._keepalive_s = now
            return Action(send=Send.ZERO)
        return Action()

    def _no_target(self, inp: Inputs, target_fresh: bool) -> Action | None:
        """Before the first engagement: warn once, then the no-target failsafe."""
        now = inp.now_s
        if self.engaged_at_s is not None:
            return None
        if target_fresh or self._target_seen_s is None:
            self._target_seen_s = now
            if target_fresh:
                return None
        missing_s = now - self._target_seen_s
        if missing_s >= self.no_target_timeout_s:
            action = self.target_lost_action
            return self._finish(now, Outcome.NO_TARGET, hold=True, mode=action,
                                event=f"{Outcome.NO_TARGET}: no target data in "
                                      f"{self.no_target_timeout_s:g} s, {action}")
        if missing_s >= self.target_timeout_s and not self._waiting_told:
            self._waiting_told = True
            return Action(send=Send.ZERO, event=self._event(
                now, f"waiting for target data ({self.no_target_timeout_s:g} s, then "
                     f"{self.target_lost_action})"))
        return None

    def _phase_tick(self, inp: Inputs, target_fresh: bool, in_phase: float) -> Action:
        now = inp.now_s
        if self.phase == Phase.ENGAGE:
            if not target_fresh or inp.vehicle_age_s > self.target_timeout_s:
                what = Failsafe.TARGET_LOST if not target_fresh else "vehicle_telemetry_stale"
                ev = self._enter(Phase.TARGET_LOST, now, f"{what}: holding")
                return Action(send=Send.ZERO, event=ev)
            return Action(send=Send.GUIDANCE)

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
            if not target_fresh and self.engaged_at_s is not None:
                # lost again while re-priming: the target-lost failsafe (hold, grace,
                # target_lost_action), not zero setpoints for ever
                ev = self._enter(Phase.TARGET_LOST, now, f"{Failsafe.TARGET_LOST}: holding")
                return Action(send=Send.ZERO, event=ev)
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
