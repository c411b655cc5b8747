"""Settings of the SITL harness (``parnav sitl``, ``docs/spec/cli.md``): :class:`SitlOptions`
and the vehicle dynamics a harness flies (the mission's ``vehicles[i].dynamics`` when
the file states them, ``docs/spec/mission-format.md``, else the harness defaults).

The mission is read duck-typed (``companion.mission.model.Mission``): this package must
not import ``companion`` (``tests/test_architecture.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from sitl_harness.faults import FaultConfig
from sitl_harness.udp import parse_url

DEFAULT_TIME_CONSTANT_S = 0.3
DEFAULT_MAX_ACCEL_M_S2 = 8.0


@dataclass(frozen=True)
class SitlOptions:
    """Harness settings; ``None`` dynamics take the mission's value when the file states
    it (``vehicles[i].dynamics``) and otherwise the harness default (0.3 s, 8 m/s^2).
    ``vehicle_index`` is the mission vehicle this harness simulates (a fleet runs one
    harness per vehicle, :mod:`sitl_harness.fleet`)."""

    autopilot: str = "px4"  # "px4" | "ardupilot"
    vehicle_url: str = "udpout://127.0.0.1:14540"
    target_url: str = "udpout://127.0.0.1:14560"
    start: str = "air"  # "air" | "ground"
    target_start: str = "offboard"  # "offboard" | "now"
    faults: FaultConfig = field(default_factory=FaultConfig)
    time_constant_s: float | None = None
    max_accel_m_s2: float | None = None  # math.inf: unlimited
    system_id: int = 1
    target_system_id: int | None = None  # None: mission link.target_system_id
    target_message: str = "follow_target"  # | "global_position_int"
    tick_hz: float = 200.0
    time_scale: float = 1.0
    # MAVLink 2 signing of both wires: None takes the mission's link.signing_key;
    # unsigned=True turns signing off whatever the mission says (tests of a bad peer)
    signing_key: bytes | None = field(default=None, repr=False)
    unsigned: bool = False
    # where the outgoing signing timestamps persist across restarts (None: not kept)
    signing_state: str | None = None
    vehicle_index: int = 0

    def __post_init__(self) -> None:
        if self.autopilot not in ("px4", "ardupilot"):
            raise ValueError(f"autopilot must be px4 or ardupilot, got {self.autopilot!r}")
        if self.start not in ("air", "ground"):
            raise ValueError(f"start must be air or ground, got {self.start!r}")
        if self.target_start not in ("offboard", "now"):
            raise ValueError(f"target_start must be offboard or now, got {self.target_start!r}")
        if not (self.tick_hz > 0 and self.time_scale > 0):
            raise ValueError("tick_hz and time_scale must be > 0")
        parse_url(self.vehicle_url)
        parse_url(self.target_url)
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ValueError("signing_key must be 32 bytes")

    def key_for(self, mission: Any) -> bytes | None:
        """The signing key the wires use (never printed)."""
        if self.unsigned:
            return None
        return self.signing_key or getattr(mission.link, "signing_key", None)


def vehicle_dynamics(mission: Any, opts: SitlOptions) -> tuple[float, float | None]:
    """(time constant s, acceleration bound m/s^2 or None: unlimited) of the simulated
    vehicle: the options', else the mission's stated ``dynamics``, else the defaults."""
    i = opts.vehicle_index
    v = mission.vehicles[i]
    given: frozenset[str] = getattr(mission, "given_keys", frozenset())
    tau = opts.time_constant_s
    if tau is None:
        tau = (v.dynamics.time_constant_s if f"vehicles[{i}].dynamics.time_constant" in given
               else DEFAULT_TIME_CONSTANT_S)
    acc = opts.max_accel_m_s2
    if acc is None:
        acc = (v.dynamics.max_accel_m_s2 if f"vehicles[{i}].dynamics.max_accel" in given
               else DEFAULT_MAX_ACCEL_M_S2)
    if acc is not None and math.isinf(acc):
        acc = None
    return float(tau), acc
