"""How an engagement ends: the outcome and failsafe names of the reports.

Shared by the offline simulator (a vehicle's ``failsafe`` in ``simulate --json``) and
the daemon (``outcome`` and ``link.failsafes`` of ``parnav run --json``,
docs/spec/cli.md). The values are the strings of those outputs, so a member is
written to JSON and logs exactly as the bare string was.
"""

from __future__ import annotations

from enum import StrEnum

__all__ = ["FAILSAFE_OUTCOMES", "Failsafe", "Outcome", "geofence_failsafe"]


class Failsafe(StrEnum):
    """An ending that is a failsafe (docs/spec/cli.md ``link.failsafes``)."""

    VEHICLE_LINK_LOST = "vehicle_link_lost"
    PILOT_OVERRIDE = "pilot_override"  # reported as "pilot_override:<mode>"
    OFFBOARD_REFUSED = "offboard_refused"
    GEOFENCE_HOLD = "geofence_hold"
    GEOFENCE_LAND = "geofence_land"
    GEOFENCE_RTL = "geofence_rtl"
    TARGET_LOST = "target_lost"  # target data stale: hold (an event, not an ending)
    NO_TARGET = "no_target"  # no target measurement ever arrived: the target-lost action
    TAKEOFF_FAILED = "takeoff_failed"  # disarmed if still landed, else hold
    ERROR = "error"  # an exception after connect: hold, then the report


class Outcome(StrEnum):
    """How a run ended (``parnav run --json`` ``outcome``)."""

    NOT_STARTED = "not_started"
    CONNECT_FAILED = "connect_failed"
    FINISHED = "finished"
    INTERCEPTED = "intercepted"
    MAX_TIME = "max_time"
    STOPPED_BY_SIGNAL = "stopped_by_signal"
    VEHICLE_LINK_LOST = "vehicle_link_lost"
    PILOT_OVERRIDE = "pilot_override"  # reported as "pilot_override:<mode>"
    OFFBOARD_REFUSED = "offboard_refused"
    TARGET_LOST_LAND = "target_lost_land"
    TARGET_LOST_RTL = "target_lost_rtl"
    GEOFENCE_HOLD = "geofence_hold"
    GEOFENCE_LAND = "geofence_land"
    GEOFENCE_RTL = "geofence_rtl"
    NO_TARGET = "no_target"  # no target data within the no-target timeout: lost action
    TAKEOFF_FAILED = "takeoff_failed"  # take-off failed after arming: disarm / hold
    ERROR = "error"  # an exception after connect: hold commanded, RunReport.error says why


# the endings that are failsafes, as the outcome's text before any ":<detail>"
FAILSAFE_OUTCOMES: tuple[Failsafe, ...] = (
    Failsafe.VEHICLE_LINK_LOST, Failsafe.PILOT_OVERRIDE, Failsafe.OFFBOARD_REFUSED,
    Failsafe.GEOFENCE_HOLD, Failsafe.GEOFENCE_LAND, Failsafe.GEOFENCE_RTL,
    Failsafe.NO_TARGET, Failsafe.TAKEOFF_FAILED, Failsafe.ERROR)


def geofence_failsafe(action: str) -> Failsafe:
    """The failsafe of a geofence ``action`` (hold / land / rtl, docs/spec/mission-format.md)."""
    return Failsafe(f"geofence_{action}")
