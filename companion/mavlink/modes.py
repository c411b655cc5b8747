"""Flight-mode names of a heartbeat and the DO_SET_MODE parameters of a mode request.

docs/spec/mavlink-notes.md "Modes": decoded with pymavlink's tables
(``mavutil.interpret_px4_mode``, ``mavutil.px4_map``, ``mavutil.mode_mapping_acm``) and
normalized to ``offboard`` (PX4 OFFBOARD, ArduPilot GUIDED), ``hold`` (PX4 AUTO.LOITER,
ArduPilot LOITER and BRAKE), ``takeoff``, ``land``, ``rtl``, else the raw name. A
heartbeat without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED reads as ``unknown``.

:class:`ModeConfirmation` decides when a heartbeat's mode becomes the session's mode:
on an unsigned link one spoofed heartbeat must not end an engagement (see its
docstring).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.protocol import SessionError

__all__ = ["HEARTBEAT_REQUEST_GAP_S", "MODE_CONFIRM_MIN_S", "ModeClaim", "ModeConfirmation",
           "decode_mode", "mode_command_params", "normalized_request"]

MODE_CONFIRM_MIN_S = 0.5  # a confirming heartbeat comes at least this long after the claim
HEARTBEAT_REQUEST_GAP_S = 0.25  # at most 4 heartbeat requests a second, whatever is spoofed
NORMALIZED_MODES = frozenset({"offboard", "hold", "takeoff", "land", "rtl"})

# normalized name -> pymavlink table name, per dialect (docs/spec/mavlink-notes.md "Modes")
_PX4_NORMALIZED = {"OFFBOARD": "offboard", "LOITER": "hold", "TAKEOFF": "takeoff",
                   "LAND": "land", "RTL": "rtl", "UNKNOWN": "unknown"}
_ARDUPILOT_NORMALIZED = {"GUIDED": "offboard", "LOITER": "hold", "BRAKE": "hold",
                         "LAND": "land", "RTL": "rtl"}
_PX4_REQUEST = {"offboard": "OFFBOARD", "hold": "LOITER", "takeoff": "TAKEOFF",
                "land": "LAND", "rtl": "RTL"}
_ARDUPILOT_REQUEST = {"offboard": "GUIDED", "hold": "LOITER", "land": "LAND", "rtl": "RTL"}


def decode_mode(autopilot: str, base_mode: int, custom_mode: int,
                vehicle_type: int = mavlink2.MAV_TYPE_QUADROTOR) -> tuple[str, str]:
    """``(normalized, raw)`` flight-mode names of a heartbeat (docs/spec/mavlink-notes.md "Modes").

    >>> decode_mode("px4", 1 | 128, 393216)
    ('offboard', 'OFFBOARD')
    >>> decode_mode("ardupilot", 1, 17)
    ('hold', 'BRAKE')
    """
    if not base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return "unknown", "UNKNOWN"
    if autopilot == "px4":
        raw = mavutil.interpret_px4_mode(base_mode, custom_mode)
        return _PX4_NORMALIZED.get(raw, raw), raw
    if autopilot == "ardupilot":
        table = mavutil.mode_mapping_bynumber(vehicle_type) or mavutil.mode_mapping_acm
        raw = table.get(custom_mode, f"Mode({custom_mode})")
        return _ARDUPILOT_NORMALIZED.get(raw, raw), raw
    return "unknown", f"Mode({custom_mode})"


def mode_command_params(autopilot: str, mode: str, armed: bool,
                        vehicle_type: int = mavlink2.MAV_TYPE_QUADROTOR) -> tuple[float, ...]:
    """DO_SET_MODE p1..p3 for a normalized or raw mode name (docs/spec/mavlink-notes.md "Modes").

    PX4: ``(1 | 128-if-armed, main mode, sub mode)`` from ``mavutil.px4_map``.
    ArduPilot: ``(1, custom mode, 0)`` from ``mavutil.mode_mapping_acm`` (or the table
    of the vehicle type). Raises ValueError for a mode the dialect does not have.
    """
    if autopilot == "px4":
        name = _PX4_REQUEST.get(mode, mode)
        if name not in mavutil.px4_map:
            raise ValueError(f"PX4 has no mode {mode!r}")
        _, main, sub = mavutil.px4_map[name]
        p1 = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        return float(p1), float(main), float(sub)
    if autopilot == "ardupilot":
        name = _ARDUPILOT_REQUEST.get(mode, mode)
        table = mavutil.mode_mapping_byname(vehicle_type) or {
            v: k for k, v in mavutil.mode_mapping_acm.items()}
        if name not in table:
            raise ValueError(f"ArduPilot has no mode {mode!r}")
        return float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(table[name]), 0.0
    raise SessionError(f"cannot set a mode on autopilot {autopilot!r}")


def normalized_request(autopilot: str, mode: str) -> str:
    """The normalized name a heartbeat shows once a requested ``mode`` (normalized or
    raw: ``GUIDED``, ``LOITER``, ``BRAKE``) is in force."""
    if mode in NORMALIZED_MODES:
        return mode
    table = _PX4_NORMALIZED if autopilot == "px4" else _ARDUPILOT_NORMALIZED
    return table.get(mode, mode)


@dataclass(frozen=True)
class ModeClaim:
    """A heartbeat's mode that waits for its confirmation; ``answered``: the autopilot
    answered a heartbeat request we sent after the claim."""

    mode: str
    raw: str
    since_s: float
    answered: bool = False


class ModeConfirmation:
    """When a vehicle heartbeat's mode becomes the session's ``mode``.

    * The first heartbeat's mode, and a heartbeat that repeats the current mode, are
      taken as they are.
    * A mode the companion asked for (DO_SET_MODE, NAV_TAKEOFF, NAV_LAND) and the
      autopilot acknowledged (COMMAND_ACK ACCEPTED, :meth:`acknowledged`) is taken at
      the first heartbeat that shows it (or at the ACK, when that heartbeat came
      first), so that ``start_offboard`` and ``hold`` keep their speed.
    * Any other mode (the pilot's, or an impostor's) is only a :class:`ModeClaim`
      until a later heartbeat of the vehicle (same system and component: the session
      gates them) shows the same mode, either after the autopilot answered the
      MAV_CMD_REQUEST_MESSAGE (HEARTBEAT) the session sends on a new claim
      (:meth:`wants_heartbeat`, at most one per :data:`HEARTBEAT_REQUEST_GAP_S`), or at
      least :data:`MODE_CONFIRM_MIN_S` after the claim (an autopilot that does not
      answer: its next periodic heartbeat). A heartbeat with another mode in between
      cancels the claim. A single spoofed heartbeat, or a burst of them, therefore
      never changes the mode: the genuine heartbeat that answers the request says
      otherwise. A pilot's change is taken within a round trip. (An impostor that also
      forges the answer and out-runs the autopilot is beyond this: signing is the
      defence on a hostile network.)
    """

    def __init__(self, min_gap_s: float = MODE_CONFIRM_MIN_S) -> None:
        self.min_gap_s = min_gap_s
        self.requested: str | None = None  # normalized mode of the last request
        self.acked: str | None = None  # requested and acknowledged, not yet seen
        self.claim: ModeClaim | None = None
        self.unconfirmed = 0  # heartbeats whose mode was not (yet) taken
        self._heartbeat_request_s = -math.inf

    def request(self, mode: str) -> None:
        """The companion asked for ``mode`` (normalized)."""
        self.requested = mode

    def acknowledged(self) -> ModeClaim | None:
        """The last request was accepted; a claim of that mode is returned to be taken."""
        self.acked = self.requested
        claim = self.claim
        if claim is not None and claim.mode == self.acked:
            self.claim, self.acked = None, None
            return claim
        return None

    def wants_heartbeat(self, now_s: float) -> bool:
        """Whether to request a heartbeat now (a claim waits, none asked for lately)."""
        if (self.claim is None or self.claim.since_s > now_s
                or now_s - self._heartbeat_request_s < HEARTBEAT_REQUEST_GAP_S):
            return False
        self._heartbeat_request_s = now_s
        return True

    def heartbeat_answered(self) -> None:
        """The autopilot acknowledged our heartbeat request (whatever its result)."""
        claim = self.claim
        if claim is not None and self._heartbeat_request_s >= claim.since_s:
            self.claim = dataclasses.replace(claim, answered=True)

    def decide(self, current: str | None, mode: str, raw: str, now_s: float) -> bool:
        """Whether a vehicle heartbeat claiming ``mode`` changes ``current`` now."""
        if current is None or mode == current:
            self.claim = None
            return True
        if mode == self.acked:
            self.claim, self.acked = None, None
            return True
        claim = self.claim
        if claim is not None and claim.mode == mode and (
                claim.answered or now_s - claim.since_s >= self.min_gap_s):
            self.claim = None
            return True
        if claim is None or claim.mode != mode:
            self.claim = ModeClaim(mode, raw, now_s)
        self.unconfirmed += 1
        return False
