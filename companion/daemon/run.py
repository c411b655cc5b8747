"""The asyncio companion daemon (``parnav run``): the thin shell around the step.

It connects a :class:`~companion.link.interface.VehicleLink` (pymavlink or MAVSDK
backend) and the target source, optionally arms and takes off, then runs one loop:
on each new vehicle telemetry sample (or, if telemetry is late, on a deadline) it asks
the :class:`~companion.daemon.supervisor.Supervisor` what to do, runs the navigation step
through the vehicle's :class:`~companion.navigation.navigator.Navigator` when guidance is due, and
sends the velocity setpoint in LOCAL_NED. Every decision and failsafe lives in the
supervisor, every number in the step; this module only moves data and time.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from companion.daemon.bounded import Decimated
from companion.daemon.fleet_arrival import FleetArrival
from companion.daemon.jsonl_log import JsonlLog
from companion.daemon.supervisor import HOLD, OFFBOARD, Inputs, Supervisor
from companion.link.factory import create_target_source, create_vehicle_link
from companion.link.interface import LinkTimeout
from companion.link.pymavlink_backend import PymavlinkVehicleLink
from companion.mavlink.session import RTT_MAX_S
from companion.mavlink.signing import DEFAULT_STATE_PATH, link_signers
from companion.mission.model import Mission
from companion.navigation.navigator import Navigator, make_estimator
from companion.navigation.scenario import target_trajectory
from companion.navigation.step import nav_params
from companion.navigation.world import body_contact, guard_for, occupancy_for, stop_time_s
from guidance.frames import enu_to_ned, ned_to_enu
from guidance.intercept import step_approach
from guidance.oracle import oracle_time_piecewise


@dataclass
class RunConfig:
    mission: Mission
    vehicle_url: str
    target_url: str
    backend: str = "pymavlink"
    rate_hz: float = 50.0
    log_dir: Path | None = None
    takeoff_alt_m: float | None = None
    connect_timeout_s: float = 30.0
    vehicle_index: int = 0
    # where the outgoing MAVLink signing timestamp persists (link.signing_key set)
    signing_state_path: Path | None = DEFAULT_STATE_PATH


GUARD_BUDGET_PERIODS = 0.5  # the guard's candidate search may take half a loop period
SETPOINT_GAP_RISK = 1e-3  # the guard's stop time covers runs of lost setpoints this likely
MAX_LOSS_ASSUMED = 0.7  # beyond this the gap estimate is capped (0.7**20 ~ 1e-3)


@dataclass
class RunReport:
    """What ``parnav run --json`` prints: the simulate-style object plus ``link``."""

    mission: Mission
    law: str
    vehicle_name: str
    outcome: str = "not_started"
    intercepted: bool = False
    time_s: float | None = None
    miss_distance_m: float = math.inf
    oracle_time_s: float | None = None
    path_length_m: float = 0.0
    setpoints_sent: int = 0
    guidance_steps: int = 0
    engaged_s: float = 0.0
    # bounded for hours-long runs (companion/daemon/bounded.py): every sample below 65536
    latencies_ms: Decimated = field(default_factory=Decimated)
    latency_max_ms: float | None = None  # exact, whatever the decimation kept
    guidance_send_times_s: Decimated = field(default_factory=Decimated)  # loop clock
    failsafes: list[str] = field(default_factory=list)
    link_rtt_max_s: float | None = None  # the largest TIMESYNC round trip the guard used
    counters: dict[str, Any] = field(default_factory=dict)
    positions_enu: Decimated = field(default_factory=Decimated)
    target_positions_enu: Decimated = field(default_factory=Decimated)
    intercept_point_enu: np.ndarray | None = None
    intercept_loop_s: float | None = None  # when, on the loop clock (fleets compare these)
    synchronous_steps: int = 0  # steps flown at a synchronous-arrival speed
    log_path: Path | None = None
    occupancy: Any = None  # the mission's occupied-cell map (obstacles.occupancy)
    radius_m: float = 0.5  # vehicle body radius, for contacts and clearance
    collisions: int = 0  # contacts of the measured track with occupied cells
    min_clearance_m: float | None = None
    guard_actions: dict[str, int] = field(default_factory=dict)

    def track(self, p_prev: np.ndarray | None, p: np.ndarray) -> None:
        """Contacts and clearance of the measured track (the body, no margin)."""
        occ = self.occupancy
        if occ is None:
            return
        hit, c = body_contact(occ, self.radius_m, p if p_prev is None else p_prev, p)
        self.collisions += hit
        if self.min_clearance_m is None or c < self.min_clearance_m:
            self.min_clearance_m = c

    def summary(self) -> dict:
        lat = np.array(list(self.latencies_ms)) if self.latencies_ms else None
        rejected = {k: 0 for k in ("malformed", "unsigned", "bad_signature", "replayed",
                                   "invalid_values", "gated")}
        rejected.update({k: int(v) for k, v in self.counters.get("rejected", {}).items()})
        miss = self.miss_distance_m if math.isfinite(self.miss_distance_m) else 0.0
        return {
            "mission": self.mission.name,
            "law": self.law,
            "sample_time_s": self.mission.sample_time_s,
            "outcome": self.outcome,
            "vehicles": [{
                "name": self.vehicle_name,
                "law": self.law,
                "intercepted": self.intercepted,
                "time_s": self.time_s,
                "miss_distance_m": round(miss, 6),
                "oracle_time_s": None if self.oracle_time_s is None
                else round(self.oracle_time_s, 6),
                "path_length_m": round(self.path_length_m, 6),
                "collisions": self.collisions,
                "min_clearance_m": self.min_clearance_m,
            }],
            "link": {
                "setpoints_sent": self.setpoints_sent,
                "rate_hz": round(self.guidance_steps / self.engaged_s, 3)
                if self.engaged_s > 0 else 0.0,
                "latency_ms": {
                    "p50": None if lat is None else round(float(np.percentile(lat, 50)), 4),
                    "p99": None if lat is None else round(float(np.percentile(lat, 99)), 4),
                    "max": None if self.latency_max_ms is None
                    else round(float(self.latency_max_ms), 4),
                },
                "failsafes": list(self.failsafes),
                "rtt_ms_max": None if self.link_rtt_max_s is None
                else round(1000.0 * self.link_rtt_max_s, 3),
                "received": int(self.counters.get("received", 0)),
                "rejected": rejected,
            },
        }


FAILSAFE_OUTCOMES = ("vehicle_link_lost", "pilot_override", "offboard_refused",
                     "geofence_hold", "geofence_land", "geofence_rtl")


def _open_links(cfg: RunConfig, tlog: Path | None, fleet: FleetArrival | None):
    """The vehicle link of the configured backend and the (pymavlink) target source."""
    link = cfg.mission.link
    v_signer, t_signer = link_signers(link.signing_key, cfg.signing_state_path)
    if cfg.backend == "pymavlink":
        # in a fleet each companion flies one vehicle: bind to its system id (behind a
        # router every companion would otherwise take the first heartbeat it hears)
        want = (cfg.mission.vehicle_system_ids()[cfg.vehicle_index]
                if len(cfg.mission.vehicles) > 1 else None)
        vehicle = PymavlinkVehicleLink(cfg.vehicle_url, tlog_path=tlog,
                                       telemetry_rate_hz=cfg.rate_hz, signer=v_signer,
                                       vehicle_system_id=want)
    else:
        if len(cfg.mission.vehicles) > 1:
            raise ValueError("a mission with several vehicles needs the pymavlink backend "
                             "(each companion binds to its vehicle's system id)")
        vehicle = create_vehicle_link(link, backend=cfg.backend, url=cfg.vehicle_url,
                                      signer=v_signer)
    target = create_target_source(link, url=cfg.target_url, signer=t_signer,
                                  peer_system_ids=() if fleet is None else fleet.peer_system_ids)
    return vehicle, target


def fleet_arrival(cfg: RunConfig) -> FleetArrival | None:
    """The synchronous-arrival planner of a companion in a fleet, or None."""
    m = cfg.mission
    if m.arrival != "synchronous" or len(m.vehicles) < 2:
        return None
    return FleetArrival(m, cfg.vehicle_index, 1.0 / cfg.rate_hz)


async def run_companion(cfg: RunConfig, stop: asyncio.Event | None = None) -> RunReport:
    """Fly the engagement; return the report. ``stop`` set = SIGINT / SIGTERM."""
    loop = asyncio.get_running_loop()
    stop = stop or asyncio.Event()
    mission = cfg.mission
    spec = mission.vehicles[cfg.vehicle_index]
    period = 1.0 / cfg.rate_hz
    occ = occupancy_for(mission)
    # a real autopilot lags its setpoints: guard the lag fan, and leave room to stop for
    # the vehicle's lag plus two loop periods plus the link's measured round trip (the
    # telemetry's age on arrival and the setpoint's delay; _engage adds it each step)
    guard = guard_for(mission, spec, occ, lagged=True,
                      stop_time=stop_time_s(spec) + 2.0 * period,
                      time_budget_s=GUARD_BUDGET_PERIODS * period)
    fence = None if mission.geofence is None else mission.geofence.bounds_m
    nav = Navigator(nav_params(spec, period, guard=guard, fence_m=fence),
                    make_estimator(mission.target.measurement, exact=False))
    report = RunReport(mission, nav.params.law.name, spec.name)
    report.occupancy, report.radius_m = occ, spec.radius_m
    log = None
    tlog = None
    if cfg.log_dir is not None:
        cfg.log_dir.mkdir(parents=True, exist_ok=True)
        report.log_path = cfg.log_dir / "flight.jsonl"
        log = JsonlLog(report.log_path)
        tlog = cfg.log_dir / "flight.tlog"
    fleet = fleet_arrival(cfg)
    vehicle, target = _open_links(cfg, tlog, fleet)

    def event(text: str, severity: int = 6) -> None:
        if log:
            log.write({"event": text, "t_wall_s": loop.time()}, loop.time(), flush=True)
        with contextlib.suppress(Exception):
            vehicle.statustext(f"parnav: {text}"[:50], severity)

    try:
        await target.open()
        try:
            await vehicle.connect(cfg.connect_timeout_s)
        except Exception as exc:
            # no vehicle (e.g. no authenticated heartbeat on a signed link): no setpoint
            # was sent; say why in the log (not by STATUSTEXT) and let the caller fail
            report.outcome = "connect_failed"
            if log:
                log.write({"event": f"connect failed: {exc}", "t_wall_s": loop.time()},
                          loop.time(), flush=True)
            raise
        event(f"vehicle connected ({vehicle.status.autopilot})")
        if cfg.takeoff_alt_m is not None and vehicle.status.landed:
            event(f"arming and taking off to {cfg.takeoff_alt_m:.1f} m")
            await vehicle.arm(15.0)
            await vehicle.takeoff(cfg.takeoff_alt_m, 60.0)
        await _engage(cfg, vehicle, target, nav, report, log, event, stop, period, fleet)
    finally:
        report.counters = _merge_counters(vehicle.counters(), target.counters())
        with contextlib.suppress(Exception):
            await vehicle.close()
        with contextlib.suppress(Exception):
            await target.close()
        if log:
            log.write({"summary": report.summary()}, loop.time(), flush=True)
            log.close()
    return report


def _merge_counters(a: dict, b: dict) -> dict:
    out = {"received": int(a.get("received", 0)) + int(b.get("received", 0)), "rejected": {}}
    for src in (a.get("rejected", {}), b.get("rejected", {})):
        for k, v in src.items():
            out["rejected"][k] = out["rejected"].get(k, 0) + int(v)
    return out


def _guard_link_delay(nav: Navigator, base_stop_s: float, status, period: float,
                      report: RunReport) -> None:
    """Widen the guard's stop time by what the link adds, as measured by TIMESYNC: the
    round trip (the vehicle is half a round trip further than its telemetry says and a
    setpoint acts half a round trip after it is sent) and, on a lossy link, the longest
    run of lost setpoints to expect (the autopilot holds the last one meanwhile):
    ``n`` periods with ``loss**n <= SETPOINT_GAP_RISK``. Without it, the fault matrix's
    wall at 300 ms latency was touched."""
    guard = nav.params.guard
    if guard is None or (status.link_rtt_s is None and status.link_loss is None):
        return
    # requests lost or answered later than RTT_MAX_S and none in time: assume the worst
    rtt = RTT_MAX_S if status.link_rtt_s is None else status.link_rtt_s
    report.link_rtt_max_s = max(report.link_rtt_max_s or 0.0, rtt)
    loss = min(status.link_loss or 0.0, MAX_LOSS_ASSUMED)
    gap = (math.ceil(math.log(SETPOINT_GAP_RISK) / math.log(loss)) * period
           if loss > 0.0 else 0.0)
    want = base_stop_s + rtt + gap
    if abs(guard.config.stop_time_s - want) > 1e-3:
        guard.config = replace(guard.config, stop_time_s=want)


async def _engage(cfg, vehicle, target, nav, report, log, event, stop, period,
                  fleet: FleetArrival | None) -> None:
    loop = asyncio.get_running_loop()
    guard = nav.params.guard
    base_stop_s = 0.0 if guard is None else guard.config.stop_time_s
    mission = cfg.mission
    R = mission.capture_radius_m
    sup = Supervisor(target_timeout_s=mission.link.target_timeout_s,
                     max_time_s=mission.max_time_s,
                     target_lost_action=mission.link.target_lost_action,
                     target_lost_grace_s=mission.link.target_lost_grace_s)
    mode_task: asyncio.Task | None = None
    last_send = -math.inf
    prev_rel = None
    prev_t = None
    prev_p = None
    k = 0
    engaged_wall = None
    traj = None
    fence_hit: str | None = None

    last_meas_arrival = None

    def ingest_target() -> None:
        """Feed a new target measurement to the tracker. Called right after a setpoint
        went out, off the telemetry-to-setpoint path (an IMM update costs most of a
        millisecond); the next step, one telemetry sample later, uses it."""
        nonlocal last_meas_arrival
        meas = target.latest_target()
        if meas is not None and meas.arrival_s != last_meas_arrival:
            last_meas_arrival = meas.arrival_s
            nav.measure(meas.arrival_s, meas.p_enu_m, meas.v_enu_m_s, meas.position_var_m2)

    async def request_mode(mode: str) -> None:
        try:
            if mode == OFFBOARD:
                await vehicle.start_offboard(3.0)
            elif mode == HOLD:
                await vehicle.hold(3.0)
            elif mode == "land":
                await vehicle.land(3.0)
            elif mode == "rtl":
                await vehicle.rtl(3.0)
        except Exception as exc:  # a refusal is normal (PX4 without a stream); retried
            event(f"mode {mode} not accepted: {exc}", 4)

    while True:
        ingest_target()
        deadline = last_send + 1.5 * period
        timeout = max(0.0, deadline - loop.time())
        with contextlib.suppress(TimeoutError, LinkTimeout):
            await asyncio.wait_for(vehicle.wait_telemetry(timeout), timeout + 0.05)
        now = loop.time()
        if now - last_send < 0.5 * period:  # a sample much too early (duplicate, burst)
            continue
        tel = vehicle.latest_telemetry()
        meas = target.latest_target()
        status = vehicle.status
        action = sup.tick(Inputs(
            now_s=now, connected=status.connected, mode=status.mode or "unknown",
            vehicle_age_s=math.inf if tel is None else now - tel.arrival_s,
            target_age_s=math.inf if meas is None else now - meas.arrival_s,
            intercepted=report.intercepted, stop_requested=stop.is_set(),
            geofence_action=fence_hit,
        ))
        if action.event:
            event(action.event, 6 if not action.finished else 5)
            if action.event.split(":")[0] in FAILSAFE_OUTCOMES or "target_lost" in action.event:
                report.failsafes.append(action.event)
        if sup.phase == "engage" and engaged_wall is None and sup.engaged_at_s is not None:
            engaged_wall = sup.engaged_at_s
            p0 = ned_to_enu(tel.p_ned_m)
            traj = _oracle(report, mission, p0, nav.params.limits.v_max_m_s)
        if action.send == "zero":
            vehicle.send_velocity_ned(np.zeros(3))
            report.setpoints_sent += 1
            last_send = now
            nav.resync()  # the limiter restarts from measured velocity on (re)engage
        elif action.send == "guidance" and tel is not None and meas is not None:
            t_eng = sup.engagement_time(now)
            est = nav.estimate_at(now, cheap=True)  # the tracker runs on the loop clock
            if est is None:  # every measurement so far was refused: keep still
                vehicle.send_velocity_ned(np.zeros(3))
                report.setpoints_sent += 1
                last_send = now
                continue
            p_V = ned_to_enu(tel.p_ned_m) + (now - tel.arrival_s) * ned_to_enu(tel.v_ned_m_s)
            _guard_link_delay(nav, base_stop_s, status, period, report)
            flight = nav.commanded_flight or nav.flight_from_velocity(ned_to_enu(tel.v_ned_m_s))
            speed = None if fleet is None else fleet.speed(
                k, t_eng, now, p_V, flight, est, nav.params, target.peers())
            step = nav.step(k, t_eng, p_V, flight, est, ned_to_enu(tel.v_ned_m_s), speed)
            report.synchronous_steps += speed is not None
            k += 1
            if step.geofence and fence_hit is None:  # braked at the fence: act next tick
                fence_hit = mission.geofence.action
                event(f"geofence: setpoint would leave the fence, {fence_hit}", 4)
            if step.guard_action != "none":
                report.guard_actions[step.guard_action] = (
                    report.guard_actions.get(step.guard_action, 0) + 1)
                if step.guard_action in ("brake", "trapped", "escape") and (
                        report.guard_actions[step.guard_action] == 1):
                    event(f"obstacle guard: {step.guard_action}", 4)
            sent_at = vehicle.send_velocity_ned(enu_to_ned(step.v_setpoint))
            sent_at = loop.time() if sent_at is None else sent_at
            report.setpoints_sent += 1
            report.guidance_steps += 1
            latency_ms = 1e3 * (sent_at - tel.arrival_s)
            report.latencies_ms.append(latency_ms)
            report.latency_max_ms = max(report.latency_max_ms or latency_ms, latency_ms)
            report.guidance_send_times_s.append(sent_at)
            last_send = now
            rel = est.p_m - p_V
            if prev_rel is not None and t_eng > prev_t:
                ap = step_approach(prev_rel, rel, t_eng - prev_t, R)
                report.miss_distance_m = min(report.miss_distance_m, ap.closest_m)
                if ap.capture_s is not None and not report.intercepted:
                    report.intercepted = True
                    report.time_s = round(prev_t + ap.capture_s, 4)
                    report.intercept_point_enu = p_V.copy()
                    report.intercept_loop_s = now - (t_eng - prev_t - ap.capture_s)
            else:
                report.miss_distance_m = min(report.miss_distance_m, float(np.linalg.norm(rel)))
            if prev_p is not None:
                report.path_length_m += float(np.linalg.norm(p_V - prev_p))
            report.track(prev_p, p_V)
            prev_rel, prev_t, prev_p = rel, t_eng, p_V
            report.positions_enu.append(p_V)
            report.target_positions_enu.append(est.p_m)
            if log:
                log.write({
                    "t": t_eng, "k": step.k, "mode": status.mode, "phase": sup.phase,
                    "p_V": p_V, "v_V": ned_to_enu(tel.v_ned_m_s),
                    "target_meas": meas.p_enu_m, "target_est": est.p_m, "target_v": est.v_m_s,
                    "rho": step.rho, "xi_L": step.xi_L, "vartheta_L": step.vartheta_L,
                    "v_cmd": step.v_cmd, "v_setpoint": step.v_setpoint,
                    "limited": [step.limited.speed, step.limited.M1, step.limited.M2],
                    "law_mode": step.law_mode, "latency_ms": latency_ms,
                    "target_P_diag": None if est.P is None else np.diag(est.P),
                    "C_LOS": step.C_LOS, "gated": nav.gated, "guard": step.guard_action,
                }, now)
        if action.request_mode and (mode_task is None or mode_task.done()):
            mode_task = asyncio.create_task(request_mode(action.request_mode))
        if action.finished:
            report.outcome = sup.outcome or "finished"
            if mode_task is not None:
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(mode_task, 5.0)
            break
    if engaged_wall is not None:
        report.engaged_s = loop.time() - engaged_wall
    del traj


def _oracle(report: RunReport, mission: Mission, p0_enu: np.ndarray, v_max: float):
    traj = target_trajectory(mission)
    K = math.ceil(mission.max_time_s / mission.sample_time_s)
    p_G = traj.positions(K + 1)
    report.oracle_time_s = oracle_time_piecewise(
        p_G, mission.sample_time_s, p0_enu, v_max, mission.capture_radius_m, mission.max_time_s)
    return traj
