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
from pathlib import Path

from companion.daemon.engagement import EngagementLoop, EventSink
from companion.daemon.fleet_arrival import FleetArrival
from companion.daemon.jsonl_log import JsonlLog
from companion.daemon.link_delay import MAX_LOSS_ASSUMED, SETPOINT_GAP_RISK
from companion.daemon.report import RunConfig, RunReport
from companion.link.factory import create_target_source, create_vehicle_link
from companion.link.interface import TargetSource, VehicleLink
from companion.link.pymavlink_backend import PymavlinkVehicleLink
from companion.mavlink.signing import link_signers
from companion.navigation.navigator import Navigator, make_estimator
from companion.navigation.outcomes import FAILSAFE_OUTCOMES, Outcome
from companion.navigation.scoring import EngagementScore
from companion.navigation.step import nav_params
from companion.navigation.world import guard_for, occupancy_for, stop_time_s

__all__ = [
    "FAILSAFE_OUTCOMES",
    "GUARD_BUDGET_PERIODS",
    "MAX_LOSS_ASSUMED",
    "SETPOINT_GAP_RISK",
    "RunConfig",
    "RunReport",
    "fleet_arrival",
    "run_companion",
]

GUARD_BUDGET_PERIODS = 0.5  # the guard's candidate search may take half a loop period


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
    """Fly the engagement; return the report. ``stop`` set = SIGINT / SIGTERM."""
    loop = asyncio.get_running_loop()
    stop = stop or asyncio.Event()
    mission = cfg.mission
    spec = mission.vehicles[cfg.vehicle_index]
    period = 1.0 / cfg.rate_hz
    occ = occupancy_for(mission)
    # a real autopilot lags its setpoints: guard the lag fan, and leave room to stop for
    # the vehicle's lag plus two loop periods; the link's measured round trip (the
    # telemetry's age on arrival and the setpoint's delay) is each step's extra input
    guard = guard_for(mission, spec, occ, lagged=True,
                      stop_time=stop_time_s(spec) + 2.0 * period,
                      time_budget_s=GUARD_BUDGET_PERIODS * period)
    fence = None if mission.geofence is None else mission.geofence.bounds_m
    nav = Navigator(nav_params(spec, period, guard=guard, fence_m=fence),
                    make_estimator(mission.target.measurement, exact=False))
    report = RunReport(mission, nav.params.law.name, spec.name)
    score = EngagementScore(mission.capture_radius_m, occ, spec.radius_m)
    log = tlog = None
    if cfg.log_dir is not None:
        cfg.log_dir.mkdir(parents=True, exist_ok=True)
        report.log_path = cfg.log_dir / "flight.jsonl"
        log = JsonlLog(report.log_path)
        tlog = cfg.log_dir / "flight.tlog"
    fleet = fleet_arrival(cfg)
    vehicle, target = _open_links(cfg, tlog, fleet)
    events = EventSink(log, vehicle, loop)
    try:
        await target.open()
        await _connect(cfg, vehicle, report, log, events, loop)
        await EngagementLoop(cfg, vehicle, target, nav, report, log, events, stop, period,
                             fleet, score).run()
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


async def _connect(cfg: RunConfig, vehicle: VehicleLink, report: RunReport,
                   log: JsonlLog | None, events: EventSink,
                   loop: asyncio.AbstractEventLoop) -> None:
    """Connect the vehicle and, if asked, arm and take off."""
    try:
        await vehicle.connect(cfg.connect_timeout_s)
    except Exception as exc:
        # no vehicle (e.g. no authenticated heartbeat on a signed link): no setpoint
        # was sent; say why in the log (not by STATUSTEXT) and let the caller fail
        report.outcome = Outcome.CONNECT_FAILED
        if log:
            log.write({"event": f"connect failed: {exc}", "t_wall_s": loop.time()},
                      loop.time(), flush=True)
        raise
    events(f"vehicle connected ({vehicle.status.autopilot})")
    if cfg.takeoff_alt_m is not None and vehicle.status.landed:
        events(f"arming and taking off to {cfg.takeoff_alt_m:.1f} m")
        await vehicle.arm(15.0)
        await vehicle.takeoff(cfg.takeoff_alt_m, 60.0)


def _merge_counters(a: dict, b: dict) -> dict:
    """The vehicle's and the target's link counters added up."""
    rejected: dict[str, int] = {}
    for src in (a.get("rejected", {}), b.get("rejected", {})):
        for k, v in src.items():
            rejected[k] = rejected.get(k, 0) + int(v)
    return {"received": int(a.get("received", 0)) + int(b.get("received", 0)),
            "rejected": rejected}
