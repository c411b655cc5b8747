"""One campaign run and what a campaign keeps of it: outcomes and their summary.

:func:`fly` flies one seed with the offline simulator; the lockstep engine
(:mod:`companion.campaign.lockstep`) produces the same :class:`VehicleOutcome` for many
seeds at once. :func:`summarize` pools outcomes into the campaign figures of
``docs/spec/cli.md``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from companion.mission.model import Mission
from companion.navigation.planning import FreeSpaceCache
from companion.sim.offline import simulate
from obstacles.occupancy import OccupancyMap

__all__ = ["RunOutcomes", "VehicleOutcome", "fly", "outcome_json", "summarize", "with_seed"]


@dataclass(frozen=True)
class VehicleOutcome:
    """What a campaign keeps of one vehicle in one run (docs/spec/cli.md simulate figures)."""

    name: str
    intercepted: bool
    time_s: float | None
    miss_distance_m: float
    oracle_time_s: float | None
    collisions: int
    # the obstacle-aware oracle t*_obs (obstacles.geodesic; None without obstacles or
    # when the target is not reachable in time), as the simulator reports it
    oracle_obstacles_time_s: float | None = None

    @property
    def time_over_oracle(self) -> float | None:
        if self.time_s is None or not self.oracle_time_s:
            return None
        return self.time_s / self.oracle_time_s

    @property
    def time_over_oracle_obstacles(self) -> float | None:
        if self.time_s is None or not self.oracle_obstacles_time_s:
            return None
        return self.time_s / self.oracle_obstacles_time_s


RunOutcomes = tuple[VehicleOutcome, ...]  # one run: every vehicle's outcome


# the planner's free spaces of this process, shared by the runs of one campaign point
_FREE_SPACES = FreeSpaceCache(max_entries=4)


def with_seed(mission: Mission, seed: int) -> Mission:
    """The mission with ``target.measurement.seed`` replaced (nothing else changes)."""
    tg = mission.target
    return replace(mission, target=replace(tg, measurement=replace(tg.measurement, seed=seed)))


def fly(mission: Mission, seed: int,
        occupancy: OccupancyMap | None = None) -> tuple[VehicleOutcome, ...]:
    """One run: the offline simulator on ``mission`` with measurement seed ``seed``."""
    # t*_obs too: its geodesic field is kept per map object and start
    # (obstacles.geodesic.geodesic_field), so a worker's seeds of one point share it;
    # so is the planner's free space (_FREE_SPACES, keyed by the map's decomposition,
    # which the worker's point cache keeps: companion/campaign/backends.py)
    res = simulate(with_seed(mission, seed), record=False, occupancy=occupancy,
                   oracle_obstacles=True, free_spaces=_FREE_SPACES)
    return tuple(
        VehicleOutcome(v.name, bool(v.intercepted), v.time_s, float(v.miss_distance_m),
                       v.oracle_time_s, int(v.collisions), v.oracle_obstacles_time_s)
        for v in res.vehicles)


def _q(values: Sequence[float], q: float) -> float | None:
    if not values:
        return None
    return round(float(np.percentile(np.asarray(values, dtype=float), q)), 6)


def summarize(outcomes: Iterable[VehicleOutcome]) -> dict[str, Any]:
    """The campaign figures over ``outcomes`` (pooled over whatever is given):
    intercept rate; intercept time p50 / p90 / max, time / oracle and time / obstacle
    oracle p50 / p90 over the intercepted runs that have one (null if none); miss
    distance p50 / p90 over all; collisions summed. ``time_over_oracle_obstacles`` is
    there only when some outcome has an obstacle oracle time (a mission with
    obstacles): obstacle-free summaries keep their keys. Percentiles are numpy's
    default (linear interpolation)."""
    items = list(outcomes)
    times = [o.time_s for o in items if o.intercepted and o.time_s is not None]
    ratios = [r for o in items if o.intercepted and (r := o.time_over_oracle) is not None]
    ratios_obs = [r for o in items
                  if o.intercepted and (r := o.time_over_oracle_obstacles) is not None]
    misses = [o.miss_distance_m for o in items if math.isfinite(o.miss_distance_m)]
    n = len(items)
    out: dict[str, Any] = {
        "intercept_rate": round(sum(o.intercepted for o in items) / n, 6) if n else 0.0,
        "time_s": {"p50": _q(times, 50), "p90": _q(times, 90),
                   "max": round(max(times), 6) if times else None},
        "time_over_oracle": {"p50": _q(ratios, 50), "p90": _q(ratios, 90)},
        "miss_distance_m": {"p50": _q(misses, 50), "p90": _q(misses, 90)},
        "collisions": int(sum(o.collisions for o in items)),
    }
    if any(o.oracle_obstacles_time_s is not None for o in items):
        out["time_over_oracle_obstacles"] = {"p50": _q(ratios_obs, 50),
                                             "p90": _q(ratios_obs, 90)}
    return out


def outcome_json(o: VehicleOutcome) -> dict[str, Any]:
    return {
        "name": o.name, "intercepted": o.intercepted,
        "time_s": None if o.time_s is None else round(o.time_s, 6),
        "miss_distance_m": round(o.miss_distance_m, 6),
        "oracle_time_s": None if o.oracle_time_s is None else round(o.oracle_time_s, 6),
        "oracle_obstacles_time_s": None if o.oracle_obstacles_time_s is None
        else round(o.oracle_obstacles_time_s, 6),
        "collisions": o.collisions,
    }
