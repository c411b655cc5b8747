"""The companion daemon (``parnav run``): a thin asyncio shell around the navigation step.

:func:`~companion.daemon.run.run_companion` opens the links and hands the flight to the
:class:`~companion.daemon.engagement.EngagementLoop` (telemetry event -> step input ->
step -> setpoint -> log); the pure :class:`~companion.daemon.supervisor.Supervisor`
makes every decision and failsafe; :class:`~companion.daemon.link_delay.LinkDelay` turns
the measured link delay into the guard's extra stop time, an input of each step;
:class:`~companion.daemon.fleet_arrival.FleetArrival` plans a fleet's common arrival;
:class:`~companion.daemon.report.RunReport` is what ``parnav run --json`` prints;
:class:`~companion.daemon.safe_stop.SafeStop` is the safety invariant in one place
(every ending but the pilot's commands the hold first, an exception included);
:class:`~companion.daemon.jsonl_log.JsonlLog` is the flight log, bounded, whose write
errors degrade logging and never the flight.
"""

from companion.daemon.bounded import Decimated
from companion.daemon.engagement import EngagementLoop, EventSink, StepInput, VehicleSample
from companion.daemon.fleet_arrival import FleetArrival
from companion.daemon.jsonl_log import JsonlLog
from companion.daemon.link_delay import LinkDelay
from companion.daemon.report import RunConfig, RunReport
from companion.daemon.run import fleet_arrival, run_companion
from companion.daemon.safe_stop import SafeStop
from companion.daemon.supervisor import Action, Inputs, Mode, Phase, Send, Supervisor

__all__ = [
    "Action",
    "Decimated",
    "EngagementLoop",
    "EventSink",
    "FleetArrival",
    "Inputs",
    "JsonlLog",
    "LinkDelay",
    "Mode",
    "Phase",
    "RunConfig",
    "RunReport",
    "SafeStop",
    "Send",
    "StepInput",
    "Supervisor",
    "VehicleSample",
    "fleet_arrival",
    "run_companion",
]
