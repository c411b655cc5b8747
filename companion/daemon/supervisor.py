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

OFFBOARD = "offboard"
HOLD = "hold"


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
    send: str | None = None  # "guidance" | "zero" | None (send nothing this tick)
    request_mode: str | None = None  # "offboard" | "hold" | None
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
    target_lost_action: str = "hold"  # hold | land | rtl (mission link.target_lost_action)
    target_lost_grace_s: float = 10.0  # more silence after target_timeout before it
    phase: str = "prime"
    engaged_at_s: float | None = None  # first entry into engage: the engagement's t = 0
    events: list[tuple[float, str]] = field(default_factory=list)
    _phase_since_s: float | None = None
    _last_mode_request_s: float = -math.inf
    outcome: str | None = None

    def _enter(self, phase: str, now_s: float, event: str | None = None) -> str | None:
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
        event = self._enter("done", now_s, outcome)
        self._last_mode_request_s = -math.inf
        return Action(send="zero" if hold else None, request_mode=HOLD if hold else None,
                      event=event, finished=True)

    def engagement_time(self, now_s: float) -> float:
        return 0.0 if self.engaged_at_s is None else now_s - self.engaged_at_s

    def tick(self, inp: Inputs) -> Action:
        now = inp.now_s
        if self._phase_since_s is None:
            self._phase_since_s = now
        if self.phase == "done":
            return Action(finished=True)
        if not inp.connected:
            return self._finish(now, "vehicle_link_lost", hold=False)
        if inp.stop_requested:
            return self._finish(now, "stopped_by_signal", hold=True)
        if inp.intercepted:
            return self._finish(now, "intercepted", hold=True)
        if inp.geofence_action is not None:
            act = self._finish(now, f"geofence_{inp.geofence_action}", hold=True)
            if inp.geofence_action != HOLD:
                act = Action(send="zero", request_mode=inp.geofence_action, event=act.event,
                             finished=True)
            return act
        if self.engaged_at_s is not None and now - self.engaged_at_s >= self.max_time_s:
            return self._finish(now, "max_time", hold=True)
        target_fresh = inp.target_age_s <= self.target_timeout_s
        in_phase = now - self._phase_since_s

        if self.phase == "engage":
            if inp.mode != OFFBOARD:
                return self._finish(now, f"pilot_override:{inp.mode}", hold=False)
            if not target_fresh or inp.vehicle_age_s > self.target_timeout_s:
                what = "target_lost" if not target_fresh else "vehicle_telemetry_stale"
                ev = self._enter("target_lost", now, f"{what}: holding")
                return Action(send="zero", event=ev)
            return Action(send="guidance")

        if self.engaged_at_s is not None and inp.mode not in (OFFBOARD, HOLD):
            # we only ever ask for OFFBOARD / GUIDED or hold: anything else is the pilot
            return self._finish(now, f"pilot_override:{inp.mode}", hold=False)

        if self.phase == "target_lost":
            if target_fresh and inp.vehicle_age_s <= self.target_timeout_s:
                ev = self._enter("prime", now, "target_regained: resuming")
                return Action(send="zero", event=ev)
            if (self.target_lost_action != HOLD and not target_fresh
                    and in_phase >= self.target_lost_grace_s):
                # the grace ran out: hand the vehicle to the autopilot's land / RTL
                action = self.target_lost_action
                self.outcome = f"target_lost_{action}"
                ev = self._enter("done", now, f"target_lost: {action} after "
                                              f"{self.target_lost_grace_s:g} s grace")
                self._last_mode_request_s = -math.inf
                return Action(request_mode=action, event=ev, finished=True)
            if inp.mode == OFFBOARD:
                if in_phase < self.zero_hold_s:
                    return Action(send="zero")
                return Action(send="zero", request_mode=self._request(HOLD, now))
            return Action()  # in hold: the autopilot holds, nothing to stream

        if self.phase == "prime":
            if not target_fresh:
                return Action(send="zero")
            if in_phase >= self.prime_s:
                self._enter("request_offboard", now)
                return Action(send="zero", request_mode=self._request(OFFBOARD, now))
            return Action(send="zero")

        if self.phase == "request_offboard":
            if inp.mode == OFFBOARD:
                first = self.engaged_at_s is None
                if first:
                    self.engaged_at_s = now
                ev = self._enter("engage", now, "engaged" if first else "re-engaged")
                return Action(send="guidance", event=ev)
            if in_phase > self.offboard_timeout_s:
                return self._finish(now, "offboard_refused", hold=True)
            return Action(send="zero", request_mode=self._request(OFFBOARD, now))
        raise AssertionError(f"unknown phase {self.phase}")
