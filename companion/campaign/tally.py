"""A campaign's figures accumulated as its outcomes arrive, in bounded memory.

Every (grid point, vehicle) has one :class:`Tally`. What is exact whatever the campaign's
size is counted as it arrives: the runs, the intercepts (so the intercept rate), the
collisions, the largest intercept time. The percentiles (intercept time, time over the
oracle and over the obstacle-aware oracle, miss distance; numpy's default linear
interpolation, as :func:`companion.campaign.outcome.summarize`) need the values
themselves: they are kept as float64 arrays (8 bytes a value, four values per vehicle
and run at most).

* Up to :data:`VALUES_MAX` vehicle-runs in the whole campaign (``runs`` x grid points x
  vehicles), every value is kept: the percentiles are exact, the same numbers as
  ``summarize`` over every outcome (percentiles do not depend on the order the runs
  arrive in).
* Past it, the values of every ``k``-th run are kept (run ``i`` of each point with
  ``i % k == 0``, ``k = ceil(vehicle-runs / VALUES_MAX)``): a systematic sample over the
  seeds, which are independent draws, so an unbiased sample of the campaign; which runs
  it holds depends only on the plan, never on the order or the worker they arrive
  from. The summary says so (``"percentile_sample": {"every": k, "runs": n}``).

So the values held never exceed ``VALUES_MAX`` plus one run per (point, vehicle): about
32 MB at most, plus as much again while a pooled percentile is computed.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from companion.campaign.outcome import VehicleOutcome

__all__ = ["VALUES_MAX", "Tally", "sample_every", "sampled_in", "summarize_tallies"]

VALUES_MAX = 1_000_000  # vehicle-runs whose values are all kept (exact percentiles)


def sample_every(vehicle_runs: int, values_max: int = VALUES_MAX) -> int:
    """``k``: the values of every ``k``-th run are kept (1: every run, exact)."""
    return max(1, math.ceil(vehicle_runs / values_max))


def sampled_in(start: int, stop: int, every: int) -> int:
    """How many run indexes ``i`` in ``[start, stop)`` have ``i % every == 0``."""
    return -(-stop // every) - -(-start // every)


@dataclass
class Tally:
    """One vehicle at one grid point: exact counts and the kept values."""

    runs: int = 0  # runs counted
    intercepted: int = 0
    collisions: int = 0
    time_max: float | None = None  # over the intercepted runs with a time
    obstacle_oracles: int = 0  # runs with an obstacle oracle time (t*_obs not None)
    sampled: int = 0  # runs whose values are kept
    times: array = field(default_factory=lambda: array("d"))  # intercepted, with a time
    ratios: array = field(default_factory=lambda: array("d"))  # time / oracle, same runs
    ratios_obs: array = field(default_factory=lambda: array("d"))  # time / t*_obs, same
    misses: array = field(default_factory=lambda: array("d"))  # finite miss distances

    def add(self, o: VehicleOutcome, count: int = 1, keep: int = 1) -> None:
        """Count ``o`` for ``count`` runs (a noise-free point's one engagement stands
        for every run) and keep its values ``keep`` times (the sampled ones of them)."""
        self.runs += count
        self.collisions += o.collisions * count
        self.obstacle_oracles += count * (o.oracle_obstacles_time_s is not None)
        if o.intercepted:
            self.intercepted += count
            if o.time_s is not None:
                self.time_max = o.time_s if self.time_max is None else max(self.time_max,
                                                                          o.time_s)
        if keep <= 0:
            return
        self.sampled += keep
        if o.intercepted and o.time_s is not None:
            self.times.extend([o.time_s] * keep)
        ratio = o.time_over_oracle
        if o.intercepted and ratio is not None:
            self.ratios.extend([ratio] * keep)
        ratio_obs = o.time_over_oracle_obstacles
        if o.intercepted and ratio_obs is not None:
            self.ratios_obs.extend([ratio_obs] * keep)
        if math.isfinite(o.miss_distance_m):
            self.misses.extend([o.miss_distance_m] * keep)


def _q(values: np.ndarray, q: float) -> float | None:
    if not values.size:
        return None
    return round(float(np.percentile(values, q)), 6)


def _joined(tallies: Sequence[Tally], name: str) -> np.ndarray:
    parts = [np.frombuffer(getattr(t, name), dtype=float) for t in tallies if getattr(t, name)]
    if not parts:
        return np.zeros(0)
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


def summarize_tallies(tallies: Sequence[Tally]) -> dict[str, Any]:
    """The campaign figures pooled over ``tallies``: the keys and the numbers of
    :func:`companion.campaign.outcome.summarize` over the same outcomes (exact
    percentiles while every value is kept)."""
    n = sum(t.runs for t in tallies)
    maxima = [t.time_max for t in tallies if t.time_max is not None]
    times, ratios, ratios_obs, misses = (
        _joined(tallies, k) for k in ("times", "ratios", "ratios_obs", "misses"))
    out: dict[str, Any] = {
        "intercept_rate": round(sum(t.intercepted for t in tallies) / n, 6) if n else 0.0,
        "time_s": {"p50": _q(times, 50), "p90": _q(times, 90),
                   "max": round(max(maxima), 6) if maxima else None},
        "time_over_oracle": {"p50": _q(ratios, 50), "p90": _q(ratios, 90)},
        "miss_distance_m": {"p50": _q(misses, 50), "p90": _q(misses, 90)},
        "collisions": int(sum(t.collisions for t in tallies)),
    }
    if any(t.obstacle_oracles for t in tallies):  # as summarize: only with obstacles
        out["time_over_oracle_obstacles"] = {"p50": _q(ratios_obs, 50),
                                             "p90": _q(ratios_obs, 90)}
    return out
