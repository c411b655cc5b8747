"""The asyncio companion daemon (``parnav run``): the thin shell around the step.

It connects a :class:`~companion.link.interface.VehicleLink` (pymavlink or MAVSDK
backend) and the target source, optionally arms and takes off, then hands the flight
to the :class:`~companion.daemon.engagement.EngagementLoop`: on each new vehicle
telemetry sample (or, if telemetry is late, on a deadline) the
:class:`~companion.daemon.supervisor.Supervisor` decides, the vehicle's
:class:`~companion.navigation.navigator.Navigator` computes the step, and the velocity
setpoint goes out in LOCAL_NED. Every decision and failsafe lives in the supervisor,
every number in the step; this module only opens, closes and reports.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import Coroutine
from pathlib import Path
from typing import Any

from companion.daemon.engagement import EngagementLoop, EventSink
from companion.daemon.fleet_arrival import FleetArrival
from companion.daemon.jsonl_log import JsonlLog
from companion.daemon.link_delay import MAX_LOSS_ASSUMED, SETPOINT_GAP_RISK
from companion.daemon.plan_process import READY_TIMEOUT_S, PlannerSetup, PlanProcess
from companion.daemon.report import RunConfig, RunReport
from companion.daemon.safe_stop import SafeStop
from companion.daemon.supervisor import Mode
from companion.link.factory import create_target_source, create_vehicle_link
from companion.link.interface import TargetSource, VehicleLink
from companion.link.pymavlink_backend import PymavlinkVehicleLink
from companion.mavlink.signing import link_signers
from companion.navigation.navigator import Navigator, make_estimator
from companion.navigation.outcomes import FAILSAFE_OUTCOMES, Outcome
from companion.navigation.planning import planning_rule
from companion.navigation.scoring import EngagementScore
from companion.navigation.step import nav_params
from companion.navigation.world import guard_for, map_spec, occupancy_for
from obstacles.occupancy import OccupancyMap

__all__ = [
    "ARM_TIMEOUT_S",
    "FAILSAFE_OUTCOMES",
    "GUARD_BUDGET_PERIODS",
    "MAX_LOSS_ASSUMED",
    "SETPOINT_GAP_RISK",
    "RunConfig",
    "RunReport",
    "fleet_arrival",
    "run_companion",
]

# integer link counters beside ``received`` / ``rejected`` (companion/link/interface.py)
LINK_EXTRA_COUNTERS = ("implausible", "tlog_errors", "tlog_dropped")
GUARD_BUDGET_PERIODS = 0.5  # the guard's candidate search may take half a loop period
ARM_TIMEOUT_S = 15.0  # the arm command's answer and the armed heartbeat


def _open_links(cfg: RunConfig, tlog: Path | None, fleet: FleetArrival | None,
                ) -> tuple[VehicleLink, TargetSource]:
    """The vehicle link of the configured backend and the (pymavlink) target source."""
    link = cfg.mission.link
    v_signer, t_signer = link_signers(link.signing_key, cfg.signing_state_path)
    vehicle: VehicleLink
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
    """Fly the engagement; return the report. ``stop`` set = SIGINT / SIGTERM.

    A connect failure raises (nothing was commanded). After connect nothing raises:
    whatever ends the run (the supervisor, a failed take-off, an exception in the loop,
    the oracle, a log write or a link method) ends through
    :class:`~companion.daemon.safe_stop.SafeStop`, which commands the hold first unless
    the pilot took over; an exception gives outcome ``error`` and ``RunReport.error``
    (a cancelled task is ``stopped_by_signal`` and re-raised after the hold). The
    summary is the log's last line."""
    loop = asyncio.get_running_loop()
    stop = stop or asyncio.Event()
    mission = cfg.mission
    spec = mission.vehicles[cfg.vehicle_index]
    period = 1.0 / cfg.rate_hz
    occ, planner = _map_and_planner(cfg)
    # a real autopilot lags its setpoints: guard the lag fan, and leave room to stop for
    # the vehicle's braking plus two loop periods; the link's measured round trip (the
    # telemetry's age on arrival and the setpoint's delay) is each step's extra input
    guard = guard_for(mission, spec, occ, lagged=True, stop_time=2.0 * period,
                      time_budget_s=GUARD_BUDGET_PERIODS * period, sample_time_s=period)
    fence = None if mission.geofence is None else mission.geofence.bounds_m
    planning = None if planner is None else planning_rule(mission)
    nav = Navigator(nav_params(spec, period, guard=guard, fence_m=fence, planning=planning),
                    make_estimator(mission.target.measurement, exact=False))
    report = RunReport(mission, nav.params.law.name, spec.name)
    score = EngagementScore(mission.capture_radius_m, occ, spec.radius_m)
    log = tlog = None
    if cfg.log_dir is not None:
        cfg.log_dir.mkdir(parents=True, exist_ok=True)
        report.log_path = cfg.log_dir / "flight.jsonl"
        log = JsonlLog(report.log_path, max_bytes=cfg.log_max_bytes,
                       min_free_bytes=cfg.log_min_free_bytes)
        tlog = cfg.log_dir / "flight.tlog"
    fleet = fleet_arrival(cfg)
    vehicle, target = _open_links(cfg, tlog, fleet)
    events = EventSink(log, vehicle, loop)
    if log is not None:
        log.on_degraded = lambda text: events(text, 4)
    stopper = SafeStop(vehicle, events)
    try:
        if planner is not None:
            await _planner_ready(planner, events)
        await target.open()
        await _connect(cfg, vehicle, report, log, loop)
        events(f"vehicle connected ({vehicle.status.autopilot})")
        try:
            if await _take_off(cfg, vehicle, report, events, stopper, stop):
                await EngagementLoop(cfg, vehicle, target, nav, report, log, events, stop,
                                     period, fleet, score, stopper, planner).run()
        except Exception as exc:
            _failed(report, events, exc)
        except BaseException:  # cancelled (Ctrl-C under asyncio.run): hold, then re-raise
            report.outcome = Outcome.STOPPED_BY_SIGNAL
            raise
        finally:
            await stopper.ensure(report.outcome)
    finally:
        if planner is not None:
            planner.close()
            report.planner = planner.stats.summary()
        await _close(report, vehicle, target, log, loop)
    return report


def _map_and_planner(cfg: RunConfig) -> tuple[OccupancyMap | None, PlanProcess | None]:
    """The mission's map, and the planner's process started first, so that it builds
    its own map and free space while this process builds the map (a planner is closed
    again when the map has nothing to plan over, or building it fails)."""
    planner = _plan_worker(cfg)
    if planner is not None:
        planner.start()
    try:
        occ = occupancy_for(cfg.mission)
    except BaseException:
        if planner is not None:
            planner.close()
        raise
    if planner is not None and getattr(occ, "decomposition", None) is None:
        planner.close()
        planner = None
    return occ, planner


def _plan_worker(cfg: RunConfig) -> PlanProcess | None:
    """The global planner's process for the flown vehicle (None: no obstacles and no
    map file, or ``map.planner.enabled: false``): it builds its own map and free space
    from the mission's obstacles and ``map`` block (companion/daemon/plan_process.py),
    so a plan never holds the loop's interpreter."""
    mission = cfg.mission
    spec = map_spec(mission)
    if not spec.planner.enabled or not (mission.obstacles or spec.file is not None):
        return None
    return PlanProcess(PlannerSetup.of(mission, cfg.vehicle_index),
                       1.0 / spec.planner.replan_hz)


async def _planner_ready(planner: PlanProcess, events: EventSink) -> None:
    """Wait (at most ``READY_TIMEOUT_S``, polling) for the planner's map and free space,
    before anything is sent; a planner that is not ready is said, and the flight goes
    on without plans (the step brakes where its line of sight is blocked)."""
    deadline = asyncio.get_running_loop().time() + READY_TIMEOUT_S
    while not planner.settled and asyncio.get_running_loop().time() < deadline:
        await asyncio.sleep(0.05)
    if not planner.ready:
        events(f"planner unavailable: {planner.stats.last_error or 'not ready in time'}", 4)


async def _close(report: RunReport, vehicle: VehicleLink, target: TargetSource,
                 log: JsonlLog | None, loop: asyncio.AbstractEventLoop) -> None:
    """Counters, links closed, the summary as the log's last line; never raises."""
    with contextlib.suppress(Exception):
        report.counters = _merge_counters(vehicle.counters(), target.counters())
    with contextlib.suppress(Exception):
        await vehicle.close()
    with contextlib.suppress(Exception):
        await target.close()
    if log:
        report.counters.update(log.counters())
        try:
            summary = report.summary()
        except Exception as exc:  # the report itself failed: say so, still close
            summary = {"outcome": report.outcome, "error": f"summary: {exc}"}
        log.write_summary({"summary": summary}, loop.time())
        log.close()


def _failed(report: RunReport, events: EventSink, exc: Exception) -> None:
    """An exception after connect: outcome ``error``, the reason reported."""
    report.outcome = Outcome.ERROR
    report.error = f"{type(exc).__name__}: {exc}"
    report.failsafes.append(Outcome.ERROR)
    events(f"error: {report.error}", 2)


async def _connect(cfg: RunConfig, vehicle: VehicleLink, report: RunReport,
                   log: JsonlLog | None, loop: asyncio.AbstractEventLoop) -> None:
    """Connect the vehicle; a failure is logged (not a STATUSTEXT) and raised."""
    try:
        await vehicle.connect(cfg.connect_timeout_s)
    except Exception as exc:
        # no vehicle (e.g. no authenticated heartbeat on a signed link): no setpoint
        # was sent; say why in the log (not by STATUSTEXT) and let the caller fail
        report.outcome = Outcome.CONNECT_FAILED
        if log:
            log.write({"event": f"connect failed: {exc}", "t_wall_s": loop.time()},
                      loop.time())
        raise


async def _take_off(cfg: RunConfig, vehicle: VehicleLink, report: RunReport,
                    events: EventSink, stopper: SafeStop, stop: asyncio.Event) -> bool:
    """Arm and take off if asked and landed; whether the engagement may start.

    The altitude is checked before anything is sent. A failure (refusal, timeout,
    exception, a stop request) after arming disarms a vehicle still on the ground
    that the companion armed, else (or when the disarm is refused) commands the hold;
    outcome ``takeoff_failed`` (``stopped_by_signal`` for a stop), ``RunReport.error``
    says why."""
    alt = cfg.takeoff_alt_m
    if alt is None or not vehicle.status.landed:
        return True
    if not (math.isfinite(alt) and alt > 0.0):
        report.outcome = Outcome.TAKEOFF_FAILED
        report.error = f"ValueError: take-off altitude must be a positive number, got {alt}"
        events(f"takeoff_failed: bad altitude {alt}", 3)
        stopper.settled("nothing armed")
        return False
    armed_before = vehicle.status.armed
    events(f"arming and taking off to {alt:.1f} m")
    try:
        stopper.owns = True
        await _unless_stopped(vehicle.arm(ARM_TIMEOUT_S), stop)
        await _unless_stopped(vehicle.takeoff(alt, cfg.takeoff_timeout_s), stop)
        return True
    except Exception as exc:
        stopped = isinstance(exc, _Stopped)
        report.outcome = Outcome.STOPPED_BY_SIGNAL if stopped else Outcome.TAKEOFF_FAILED
        report.error = f"take-off failed: {type(exc).__name__}: {exc}"
        report.failsafes.append(report.outcome)
        events(f"{report.outcome}: {exc}", 3)
    status = vehicle.status
    if not status.armed:
        stopper.settled("not armed")
    elif not (status.landed and not armed_before and await stopper.disarm()):
        # in the air, armed by someone else, or the disarm refused: the take-off began
        # (its command was on the wire when the stop came) and the vehicle left the
        # ground meanwhile; the hold, as at every other end
        await stopper.command(Mode.HOLD)
    return False


class _Stopped(Exception):
    def __str__(self) -> str:
        return "stop requested (signal)"


async def _unless_stopped(coro: Coroutine[Any, Any, None], stop: asyncio.Event) -> None:
    """``await coro``, unless ``stop`` is set first (then it is cancelled)."""
    work = asyncio.ensure_future(coro)
    waiter = asyncio.ensure_future(stop.wait())
    try:
        await asyncio.wait({work, waiter}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        waiter.cancel()
        if not work.done():
            work.cancel()
            await asyncio.wait({work}, timeout=1.0)
    if work.cancelled():
        raise _Stopped()
    work.result()


def _merge_counters(a: dict, b: dict) -> dict:
    """The vehicle's and the target's link counters added up: ``received``, ``rejected``
    by reason, and the pymavlink links' ``implausible``, ``tlog_errors``, ``tlog_dropped``."""
    rejected: dict[str, int] = {}
    for src in (a.get("rejected", {}), b.get("rejected", {})):
        for k, v in src.items():
            rejected[k] = rejected.get(k, 0) + int(v)
    merged: dict = {"rejected": rejected}
    for key in ("received", *LINK_EXTRA_COUNTERS):
        merged[key] = int(a.get(key, 0)) + int(b.get(key, 0))
    return merged
