"""What the companion daemon is asked to fly and what it reports (``parnav run``).

:class:`RunConfig` is the run's configuration (the command line's ``run`` options,
docs/spec/cli.md); :class:`RunReport` collects the run as it flies and gives the
``parnav run --json`` object (:meth:`RunReport.summary`). The engagement's figures come
from the one scorer, :class:`companion.navigation.scoring.EngagementScore`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from companion.daemon.bounded import Decimated
from companion.daemon.jsonl_log import DEFAULT_MAX_BYTES, DEFAULT_MIN_FREE_BYTES
from companion.mavlink.signing import DEFAULT_STATE_PATH
from companion.mission.model import Mission
from companion.navigation.outcomes import Outcome
from companion.navigation.scoring import EngagementScore

__all__ = ["RunConfig", "RunReport"]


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
    takeoff_timeout_s: float = 60.0  # --takeoff: the climb to the altitude, at most
    # the flight log's bounds (companion/daemon/jsonl_log.py)
    log_max_bytes: int = DEFAULT_MAX_BYTES
    log_min_free_bytes: int = DEFAULT_MIN_FREE_BYTES


@dataclass
class RunReport:
    """What ``parnav run --json`` prints: the simulate-style object plus ``link``."""

    mission: Mission
    law: str
    vehicle_name: str
    outcome: str = Outcome.NOT_STARTED  # an Outcome, "pilot_override:<mode>" for that one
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
    failsafes: list[str] = field(default_factory=list)  # the failsafe events, in order
    link_rtt_max_s: float | None = None  # the largest TIMESYNC round trip the guard used
    counters: dict[str, Any] = field(default_factory=dict)
    positions_enu: Decimated = field(default_factory=Decimated)
    target_positions_enu: Decimated = field(default_factory=Decimated)
    intercept_point_enu: np.ndarray | None = None
    intercept_loop_s: float | None = None  # when, on the loop clock (fleets compare these)
    synchronous_steps: int = 0  # steps flown at a synchronous-arrival speed
    log_path: Path | None = None
    collisions: int = 0  # contacts of the measured track with occupied cells
    min_clearance_m: float | None = None
    guard_actions: dict[str, int] = field(default_factory=dict)
    nav_modes: dict[str, int] = field(default_factory=dict)  # guided steps per NavMode
    # the global planner's thread (companion/daemon/plan_worker.py): None without one
    planner: dict[str, Any] | None = None
    # why the run ended badly, as "<type>: <message>" (the summary's "error"): the
    # exception of outcome "error", the failure of "takeoff_failed"; None otherwise
    error: str | None = None

    def record_score(self, score: EngagementScore) -> None:
        """The engagement's score so far (:class:`companion.navigation.scoring.EngagementScore`
        of the measured track); the intercept time to 0.1 ms, as the loop clock resolves it."""
        self.intercepted = score.intercepted
        self.time_s = None if score.time_s is None else round(score.time_s, 4)
        self.intercept_point_enu = score.intercept_point_m
        self.miss_distance_m, self.path_length_m = score.miss_distance_m, score.path_length_m
        self.collisions, self.min_clearance_m = score.collisions, score.min_clearance_m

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
            "error": self.error,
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
                "nav_modes": {str(k): int(v) for k, v in self.nav_modes.items()},
                "planner": self.planner,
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
                # own positions refused as impossible jumps (also in invalid_values)
                "implausible": int(self.counters.get("implausible", 0)),
                # the tlog stopped by a write error, its size bound or the free-space floor
                "tlog": {"errors": int(self.counters.get("tlog_errors", 0)),
                         "dropped": int(self.counters.get("tlog_dropped", 0))},
            },
            # the flight log's degradation (companion/daemon/jsonl_log.py)
            "log": {"errors": int(self.counters.get("log_errors", 0)),
                    "dropped": int(self.counters.get("log_dropped", 0))},
        }
