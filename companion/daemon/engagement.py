"""The daemon's engagement loop: telemetry event -> step input -> navigation step ->
setpoint -> log, one way.

:class:`EngagementLoop` waits for the vehicle's next telemetry sample (or, when it is
late, a deadline of 1.5 loop periods), asks the
:class:`~companion.daemon.supervisor.Supervisor` what to do and, when guidance is due,
builds one :class:`StepInput` from what the event carried: the sample converted to ENU
once (:func:`guidance.frames.ned_to_enu`) and extrapolated to now, the target
estimate, the synchronous-arrival speed and the stop time the link adds
(:class:`~companion.daemon.link_delay.LinkDelay`). The input goes to the vehicle's
:class:`~companion.navigation.navigator.Navigator` (the pure
:func:`~companion.navigation.step.nav_step`); its setpoint is sent in LOCAL_NED, scored
(:class:`~companion.navigation.scoring.EngagementScore`) and logged. Nothing here
changes the core's configuration; every decision is the supervisor's, every number the
step's.

The safety invariant is :class:`~companion.daemon.safe_stop.SafeStop`'s: whenever the
companion stops commanding for any reason but the pilot taking over, it first commands
the autopilot's hold (or the fence / lost action the supervisor chose); the loop's end
goes through it, and so does an exception (``run_companion``). The oracle's intercept
time is a report figure only: a target path that is not finite over the mission's
horizon gives ``oracle_time_s = None`` and an event, never an exception. The geofence
is watched on the measured position too (:class:`FenceWatch`): a late step can skip
past the fence between two setpoints, so a vehicle measured outside after having been
inside takes the fence action at once.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from dataclasses import dataclass, replace

import numpy as np

from companion.daemon.fleet_arrival import FleetArrival
from companion.daemon.jsonl_log import JsonlLog
from companion.daemon.link_delay import LinkDelay
from companion.daemon.plan_process import PlanProcess
from companion.daemon.plan_worker import PlanRequest, PlanWorker
from companion.daemon.report import RunConfig, RunReport
from companion.daemon.safe_stop import SafeStop, request_mode
from companion.daemon.supervisor import Action, Inputs, Mode, Phase, Send, Supervisor
from companion.link.interface import LinkTimeout, TargetSource, VehicleLink
from companion.mavlink.events import TargetMeasurement, VehicleTelemetry
from companion.mission.model import Mission
from companion.navigation.navigator import Navigator
from companion.navigation.outcomes import FAILSAFE_OUTCOMES, Failsafe, Outcome
from companion.navigation.scenario import target_trajectory
from companion.navigation.scoring import EngagementScore
from companion.navigation.step import NavStep
from estimation.target_estimate import TargetEstimate
from guidance.frames import enu_to_ned, ned_to_enu
from guidance.oracle import oracle_time_piecewise
from obstacles.avoidance import GuardAction
from obstacles.planner import Plan

__all__ = ["EngagementLoop", "EventSink", "FenceWatch", "StepInput", "VehicleSample"]

MODE_TIMEOUT_S = 3.0  # how long one mode request waits for the autopilot's answer
# guard actions worth a STATUSTEXT the first time they happen
_GUARD_EVENTS = (GuardAction.BRAKE, GuardAction.TRAPPED, GuardAction.ESCAPE)


@dataclass(frozen=True)
class VehicleSample:
    """One telemetry sample in the mission's ENU frame (converted once)."""

    telemetry: VehicleTelemetry
    p_enu_m: np.ndarray
    v_enu_m_s: np.ndarray

    @classmethod
    def of(cls, telemetry: VehicleTelemetry) -> VehicleSample:
        return cls(telemetry, ned_to_enu(telemetry.p_ned_m), ned_to_enu(telemetry.v_ned_m_s))

    def position_at(self, now_s: float) -> np.ndarray:
        """The position extrapolated from the sample's arrival to ``now_s``."""
        return self.p_enu_m + (now_s - self.telemetry.arrival_s) * self.v_enu_m_s


@dataclass(frozen=True)
class StepInput:
    """Everything one guidance step is fed, built from the telemetry event."""

    k: int
    t_s: float  # engagement time
    now_s: float  # loop clock
    sample: VehicleSample
    p_enu_m: np.ndarray  # the sample's position extrapolated to now_s
    target: TargetMeasurement  # the latest measurement (logged)
    estimate: TargetEstimate  # the tracker's estimate at now_s
    extra_stop_s: float  # the guard's stop time added by the link


class EventSink:
    """Phase changes and failsafes: a log record and a STATUSTEXT. Never raises."""

    def __init__(self, log: JsonlLog | None, vehicle: VehicleLink,
                 loop: asyncio.AbstractEventLoop) -> None:
        self.log, self.vehicle, self.loop = log, vehicle, loop

    def __call__(self, text: str, severity: int = 6) -> None:
        if self.log:
            self.log.write({"event": text, "t_wall_s": self.loop.time()}, self.loop.time())
        with contextlib.suppress(Exception):
            self.vehicle.statustext(f"parnav: {text}"[:50], severity)


@dataclass
class FenceWatch:
    """The fence on the measured position: ``outside(p)`` is True the first time the
    vehicle is measured outside ``bounds`` ((min, max) ENU corners) after having been
    measured inside (a vehicle that starts outside is the step's to bring in)."""

    lo: np.ndarray
    hi: np.ndarray
    was_inside: bool = False

    @classmethod
    def of(cls, bounds: np.ndarray) -> FenceWatch:
        b = np.asarray(bounds, dtype=float)
        return cls(b[0], b[1])

    def outside(self, p_enu_m: np.ndarray) -> bool:
        inside = bool(np.all(p_enu_m >= self.lo) and np.all(p_enu_m <= self.hi))
        if inside:
            self.was_inside = True
            return False
        return self.was_inside


class EngagementLoop:
    """One companion's engagement, from the first tick to the supervisor's finish."""

    def __init__(self, cfg: RunConfig, vehicle: VehicleLink, target: TargetSource,
                 nav: Navigator, report: RunReport, log: JsonlLog | None,
                 events: EventSink, stop: asyncio.Event, period_s: float,
                 fleet: FleetArrival | None, score: EngagementScore,
                 stopper: SafeStop,
                 planner: PlanWorker | PlanProcess | None = None) -> None:
        self.mission: Mission = cfg.mission
        self.vehicle, self.target, self.nav = vehicle, target, nav
        self.report, self.log, self.events, self.stop = report, log, events, stop
        self.period_s, self.fleet, self.score = period_s, fleet, score
        link = self.mission.link
        self.sup = Supervisor.for_link(link.target_timeout_s, link.target_lost_grace_s,
                                       link.target_lost_action, self.mission.max_time_s)
        self.stopper = stopper
        self.planner = planner  # the global planner (its process; None: no map / disabled)
        self.step_plan: Plan | None = None  # the plan the last step was given
        self.plan_logged: Plan | None = None  # the plan last written to the log
        fence = self.mission.geofence
        self.fence = None if fence is None else FenceWatch.of(fence.bounds_m)
        self.link_delay = LinkDelay(period_s)
        self.loop = asyncio.get_running_loop()
        self.mode_task: asyncio.Task[None] | None = None
        self.last_send_s = -math.inf
        self.k = 0
        self.engaged_wall_s: float | None = None
        self.fence_hit: str | None = None
        self.last_measurement_s: float | None = None
        self.sample: VehicleSample | None = None
        self.idle = False  # the last tick sent nothing (the autopilot holds)
        self.prev: StepInput | None = None  # the last scored step

    async def run(self) -> None:
        """Tick until the supervisor finishes; the report holds the engagement. On an
        exception a pending mode request is dropped (the caller's SafeStop holds)."""
        try:
            await self._ticks()
        finally:
            task = self.mode_task
            if task is not None and not task.done():
                task.cancel()
            if self.engaged_wall_s is not None:
                self.report.engaged_s = self.loop.time() - self.engaged_wall_s

    async def _ticks(self) -> None:
        while True:
            self._ingest_target()
            sample = await self._next_sample()
            now = self.loop.time()
            if now - self.last_send_s < 0.5 * self.period_s:
                continue  # a sample much too early (duplicate, burst)
            meas = self.target.latest_target()
            action = self._supervise(now, sample, meas)
            self.idle = action.send is None
            if action.send == Send.ZERO:
                self._send_zero(now)
                self.nav.resync()  # the limiter restarts from measured velocity on (re)engage
            elif action.send == Send.GUIDANCE and sample is not None and meas is not None:
                self._guide(now, sample, meas)
            if action.finished:
                await self._finish(action.request_mode)
                break
            if action.request_mode and (self.mode_task is None or self.mode_task.done()):
                self.mode_task = asyncio.create_task(self._request_mode(action.request_mode))

    def _ingest_target(self) -> None:
        """Feed a new target measurement to the tracker. Called right after a setpoint
        went out, off the telemetry-to-setpoint path (an IMM update costs most of a
        millisecond); the next step, one telemetry sample later, uses it."""
        meas = self.target.latest_target()
        if meas is not None and meas.arrival_s != self.last_measurement_s:
            self.last_measurement_s = meas.arrival_s
            self.nav.measure(meas.arrival_s, meas.p_enu_m, meas.v_enu_m_s, meas.position_var_m2)

    async def _next_sample(self) -> VehicleSample | None:
        """The next telemetry event's sample; at the deadline (telemetry late, no event)
        the link's latest sample. The deadline is 1.5 periods after the last setpoint
        or, while there is nothing to stream (the autopilot holds), a period from now:
        a loop that sends nothing waits for telemetry instead of spinning."""
        now = self.loop.time()
        deadline = self.last_send_s + 1.5 * self.period_s
        if self.idle:
            deadline = max(deadline, now + self.period_s)
        timeout = max(0.0, deadline - now)
        telemetry: VehicleTelemetry | None = None
        with contextlib.suppress(TimeoutError, LinkTimeout):
            telemetry = await asyncio.wait_for(self.vehicle.wait_telemetry(timeout),
                                               timeout + 0.05)
        if telemetry is None:
            telemetry = self.vehicle.latest_telemetry()
        if telemetry is None:
            return None
        if self.sample is None or self.sample.telemetry is not telemetry:
            self.sample = VehicleSample.of(telemetry)  # one frame conversion per sample
            self._watch_fence(self.sample)
        return self.sample

    def _watch_fence(self, sample: VehicleSample) -> None:
        """A vehicle measured outside the fence after having been inside: the fence
        action at the next decision (the core's check only sees one period's flight)."""
        if self.fence is None or self.fence_hit is not None or self.sup.engaged_at_s is None:
            return
        if self.fence.outside(sample.p_enu_m):
            assert self.mission.geofence is not None
            self.fence_hit = self.mission.geofence.action
            self.events(f"geofence: vehicle measured outside the fence, {self.fence_hit}", 4)

    def _supervise(self, now: float, sample: VehicleSample | None,
                   meas: TargetMeasurement | None) -> Action:
        """The supervisor's answer to this tick; its events reported, the oracle time
        taken at the first entry into ``engage``."""
        status = self.vehicle.status
        action = self.sup.tick(Inputs(
            now_s=now, connected=status.connected, mode=status.mode or "unknown",
            vehicle_age_s=math.inf if sample is None else now - sample.telemetry.arrival_s,
            target_age_s=math.inf if meas is None else now - meas.arrival_s,
            intercepted=self.score.intercepted, stop_requested=self.stop.is_set(),
            geofence_action=self.fence_hit,
        ))
        if action.event:
            self.events(action.event, 6 if not action.finished else 5)
            if (action.event.split(":")[0] in FAILSAFE_OUTCOMES
                    or Failsafe.TARGET_LOST in action.event):
                self.report.failsafes.append(action.event)
        if (self.sup.phase == Phase.ENGAGE and self.engaged_wall_s is None
                and self.sup.engaged_at_s is not None and sample is not None):
            self.engaged_wall_s = self.sup.engaged_at_s
            self.stopper.owns = True
            try:
                self.report.oracle_time_s = _oracle_time(self.mission, sample.p_enu_m,
                                                         self.nav.params.limits.v_max_m_s)
            except Exception as exc:  # a report figure: never worth the flight
                self.report.oracle_time_s = None
                self.events(f"oracle time unknown: {type(exc).__name__}: {exc}", 4)
        return action

    def _send_zero(self, now: float) -> None:
        self.vehicle.send_velocity_ned(np.zeros(3))
        self.report.setpoints_sent += 1
        self.last_send_s = now

    def _guide(self, now: float, sample: VehicleSample, meas: TargetMeasurement) -> None:
        """One guidance step: input, navigation step, setpoint, score, log."""
        est = self.nav.estimate_at(now, cheap=True)  # the tracker runs on the loop clock
        if est is None:  # every measurement so far was refused: keep still
            self._send_zero(now)
            return
        inp = self._step_input(now, sample, meas, est)
        step = self._step(inp)
        sent_at = self.vehicle.send_velocity_ned(enu_to_ned(step.v_setpoint))
        sent_at = self.loop.time() if sent_at is None else sent_at
        report = self.report
        report.setpoints_sent += 1
        report.guidance_steps += 1
        latency_ms = 1e3 * (sent_at - sample.telemetry.arrival_s)
        report.latencies_ms.append(latency_ms)
        report.latency_max_ms = max(report.latency_max_ms or latency_ms, latency_ms)
        report.guidance_send_times_s.append(sent_at)
        self.last_send_s = now
        self._score(inp)
        if self.planner is not None:  # the next plan, off the telemetry-to-setpoint path
            # the estimate is stamped on the loop clock, the plan on engagement time:
            # the planner extrapolates the track from the estimate's stamp
            at_t = replace(inp.estimate, t_s=inp.t_s)
            self.planner.post(PlanRequest(inp.t_s, inp.p_enu_m, at_t, step.nav_mode))
        report.positions_enu.append(inp.p_enu_m)
        report.target_positions_enu.append(est.p_m)
        if self.log:
            self._log(inp, step, latency_ms)

    def _step_input(self, now: float, sample: VehicleSample, meas: TargetMeasurement,
                    est: TargetEstimate) -> StepInput:
        extra_stop_s = 0.0
        if self.nav.params.guard is not None:  # the link's delay, measured by TIMESYNC
            extra_stop_s = self.link_delay.extra_stop_s(self.vehicle.status)
            self.report.link_rtt_max_s = self.link_delay.rtt_max_s
        return StepInput(self.k, self.sup.engagement_time(now), now, sample,
                         sample.position_at(now), meas, est, extra_stop_s)

    def _step(self, inp: StepInput) -> NavStep:
        """The navigation step of ``inp``; a fence hit and the guard's actions noted."""
        nav = self.nav
        v_enu = inp.sample.v_enu_m_s
        flight = nav.commanded_flight or nav.flight_from_velocity(v_enu)
        speed = None if self.fleet is None else self.fleet.speed(
            inp.k, inp.t_s, inp.now_s, inp.p_enu_m, flight, inp.estimate, nav.params,
            self.target.peers())
        plan = self.step_plan = None if self.planner is None else self.planner.latest()
        step = nav.step(inp.k, inp.t_s, inp.p_enu_m, flight, inp.estimate, v_enu, speed,
                        inp.extra_stop_s, plan)
        self.report.synchronous_steps += speed is not None
        modes = self.report.nav_modes
        modes[step.nav_mode] = modes.get(step.nav_mode, 0) + 1
        self.k += 1
        if step.geofence and self.fence_hit is None:  # braked at the fence: act next tick
            assert self.mission.geofence is not None
            self.fence_hit = self.mission.geofence.action
            self.events(f"geofence: setpoint would leave the fence, {self.fence_hit}", 4)
        action = step.guard_action
        if action != GuardAction.NONE:
            counts = self.report.guard_actions
            counts[action] = counts.get(action, 0) + 1
            if action in _GUARD_EVENTS and counts[action] == 1:
                self.events(f"obstacle guard: {action}", 4)
        return step

    def _score(self, inp: StepInput) -> None:
        """Score the measured track from the last step to this one."""
        rel = inp.estimate.p_m - inp.p_enu_m
        prev = self.prev
        if prev is None:
            self.score.begin(inp.p_enu_m, rel)
            self.score.contact(inp.p_enu_m, inp.p_enu_m)
        else:
            dt = inp.t_s - prev.t_s
            scored = self.score.advance(prev.t_s, dt if dt > 0.0 else 0.0, prev.p_enu_m,
                                        inp.p_enu_m, prev.estimate.p_m - prev.p_enu_m, rel,
                                        track_ends_at_capture=False)
            if scored.capture_s is not None:
                self.report.intercept_loop_s = inp.now_s - (dt - scored.capture_s)
        self.report.record_score(self.score)
        self.prev = inp

    def _log(self, inp: StepInput, step: NavStep, latency_ms: float) -> None:
        assert self.log is not None
        est = inp.estimate
        self.log.write({
            "t": inp.t_s, "k": step.k, "mode": self.vehicle.status.mode,
            "phase": self.sup.phase, "p_V": inp.p_enu_m, "v_V": inp.sample.v_enu_m_s,
            "target_meas": inp.target.p_enu_m, "target_est": est.p_m, "target_v": est.v_m_s,
            "target_a": est.a_m_s2,
            "rho": step.rho, "xi_L": step.xi_L, "vartheta_L": step.vartheta_L,
            "v_cmd": step.v_cmd, "v_setpoint": step.v_setpoint,
            "limited": [step.limited.speed, step.limited.M1, step.limited.M2],
            "law_mode": step.law_mode, "latency_ms": latency_ms,
            "target_P_diag": None if est.P is None else np.diag(est.P),
            "C_LOS": step.C_LOS, "gated": self.nav.gated, "guard": step.guard_action,
            "nav_mode": step.nav_mode, "plan_status": step.plan_status,
        }, inp.now_s)
        plan = self.step_plan
        if plan is not None and plan is not self.plan_logged:  # each plan once, when first seen
            self.plan_logged = plan
            self.log.write({"t": inp.t_s, "plan": {
                "status": plan.status, "t_s": plan.t_s, "goal": plan.goal_m,
                "length_m": plan.length_m, "t_go_s": plan.t_go_s,
                "waypoints": plan.waypoints_m}}, inp.now_s)

    async def _request_mode(self, mode: str) -> None:
        """Ask for a mode; a refusal is normal (PX4 without a stream) and retried."""
        if mode == Mode.OFFBOARD:
            self.stopper.owns = True
        try:
            await request_mode(self.vehicle, mode, MODE_TIMEOUT_S)
        except Exception as exc:
            self.events(f"mode {mode} not accepted: {exc}", 4)

    async def _finish(self, mode: str | None) -> None:
        """The supervisor finished: its last command (through :class:`SafeStop`, after
        any pending mode request is dropped), then the outcome."""
        self.report.outcome = self.sup.outcome or Outcome.FINISHED
        task, self.mode_task = self.mode_task, None
        if task is not None and not task.done():
            task.cancel()
            await asyncio.wait({task}, timeout=1.0)  # its cancellation is not ours
        if mode is not None:
            await self.stopper.command(mode)


def _oracle_time(mission: Mission, p0_enu: np.ndarray, v_max: float) -> float | None:
    """The oracle's intercept time from the vehicle's position at engagement."""
    K = math.ceil(mission.max_time_s / mission.sample_time_s)
    p_G = target_trajectory(mission).positions(K + 1)
    return oracle_time_piecewise(p_G, mission.sample_time_s, p0_enu, v_max,
                                 mission.capture_radius_m, mission.max_time_s)
