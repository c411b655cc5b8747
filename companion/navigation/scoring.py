"""The engagement's score, written once: intercept, its time, miss distance, path
length, contacts and clearance.

The offline simulator (:mod:`companion.sim.offline`) scores the true track step by step,
the daemon (:mod:`companion.daemon.engagement`) the measured track sample by sample,
and the lockstep campaign engine (:mod:`companion.campaign.lockstep`) many runs at once
through the batch twin :class:`EngagementScoreBatch` (tested row by row against
:class:`EngagementScore`). The definitions are those of docs/spec/cli.md's figures:

* intercept: the first time within a step the range falls to the capture radius,
  detected continuously (:func:`guidance.intercept.step_approach`,
  docs/spec/guidance-math.md §4);
* miss distance: the closest approach over every step flown;
* path length: the track's length, up to the capture point where the track is known
  within the step (the simulator), else sample to sample;
* contacts and clearance: :func:`companion.navigation.world.body_contact` on every
  segment of the track (the body, no safety margin).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from companion.navigation.world import body_contact
from guidance.intercept import step_approach, step_approach_batch
from obstacles.occupancy import OccupancyMap

__all__ = ["EngagementScore", "EngagementScoreBatch", "ScoredStep"]


@dataclass(frozen=True)
class ScoredStep:
    """One scored step: its closest approach, the capture time into it (None: no
    capture) and where the scored track ends (the capture point or the step's end)."""

    closest_m: float
    capture_s: float | None
    end_m: np.ndarray


@dataclass
class EngagementScore:
    """The running score of one vehicle's engagement.

    ``occupancy`` (None: no map) and ``body_radius_m`` score contacts and clearance.
    :meth:`begin` takes the first point of the track, :meth:`advance` each step."""

    capture_radius_m: float
    occupancy: OccupancyMap | None = None
    body_radius_m: float = 0.5
    intercepted: bool = False
    time_s: float | None = None
    miss_distance_m: float = math.inf
    path_length_m: float = 0.0
    collisions: int = 0
    min_clearance_m: float | None = None
    intercept_point_m: np.ndarray | None = field(default=None, repr=False)

    def begin(self, p_m: np.ndarray, rel_m: np.ndarray,
              capture_time_s: float | None = None) -> None:
        """The track's first point ``p_m`` with the target at ``p_m + rel_m``: the range
        is the miss so far and the clearance is the start's. With ``capture_time_s``
        (the simulator, which knows the true start) a start within the capture radius
        is an intercept at that time; without it (the daemon) steps decide."""
        d0 = float(np.linalg.norm(rel_m))
        self.miss_distance_m = min(self.miss_distance_m, d0)
        if self.occupancy is not None:
            clearance = body_contact(self.occupancy, self.body_radius_m, p_m, p_m)[1]
            self._clearance(clearance)
        if capture_time_s is not None and d0 <= self.capture_radius_m:
            self._capture(capture_time_s, np.array(p_m, dtype=float))

    def advance(self, t0_s: float, dt_s: float, p0_m: np.ndarray, p1_m: np.ndarray,
                rel0_m: np.ndarray, rel1_m: np.ndarray,
                track_ends_at_capture: bool = True) -> ScoredStep:
        """Score one step of ``dt_s`` from ``t0_s``: the vehicle from ``p0_m`` to ``p1_m``,
        the target at ``p + rel`` at either end (straight segments within the step).

        ``track_ends_at_capture``: the track is known within the step (the simulator)
        and stops at the capture point; else (the daemon's measured samples) it runs
        to ``p1_m``. A step of no duration scores the range at its end."""
        if dt_s > 0.0:
            approach = step_approach(rel0_m, rel1_m, dt_s, self.capture_radius_m)
            closest, capture = approach.closest_m, approach.capture_s
        else:
            closest, capture = float(np.linalg.norm(rel1_m)), None
        self.miss_distance_m = min(self.miss_distance_m, closest)
        end = p1_m
        if capture is not None and not self.intercepted:
            if track_ends_at_capture:
                end = p0_m + (capture / dt_s) * (p1_m - p0_m)
            self._capture(t0_s + capture, np.array(end, dtype=float))
        else:
            capture = None
        self.path_length_m += float(np.linalg.norm(end - p0_m))
        self.contact(p0_m, end)
        return ScoredStep(closest, capture, end)

    def contact(self, p0_m: np.ndarray, p1_m: np.ndarray) -> None:
        """Contacts (segments whose swept body touched an occupied cell) and the minimum
        clearance (body surface to the nearest occupied cell) of one track segment."""
        if self.occupancy is None:
            return
        hit, clearance = body_contact(self.occupancy, self.body_radius_m, p0_m, p1_m)
        self.collisions += hit
        self._clearance(clearance)

    def _clearance(self, clearance_m: float) -> None:
        if self.min_clearance_m is None or clearance_m < self.min_clearance_m:
            self.min_clearance_m = clearance_m

    def _capture(self, t_s: float, p_m: np.ndarray) -> None:
        self.intercepted, self.time_s, self.intercept_point_m = True, t_s, p_m


@dataclass
class EngagementScoreBatch:
    """Batch twin of :class:`EngagementScore` for runs in lockstep (the runs along the
    first axis): intercept, its time (NaN: none) and miss distance; row ``b`` equals the
    scalar score of run ``b`` (tested row by row). No path length, contacts or clearance:
    the lockstep engine flies obstacle-free missions and keeps none of them."""

    capture_radius_m: float
    intercepted: np.ndarray  # (B,) bool
    time_s: np.ndarray  # (B,), NaN until intercepted
    miss_distance_m: np.ndarray  # (B,)

    @classmethod
    def begin(cls, rel_m: np.ndarray, capture_radius_m: float,
              capture_time_s: float = 0.0) -> EngagementScoreBatch:
        """Every run's first point, the target at ``rel_m`` (B, 3) from it: as
        :meth:`EngagementScore.begin` with ``capture_time_s``."""
        d0 = np.linalg.norm(rel_m, axis=-1)
        inside = d0 <= capture_radius_m
        time_s = np.full(d0.shape, np.nan)
        time_s[inside] = capture_time_s
        return cls(capture_radius_m, inside.copy(), time_s, d0)

    def advance(self, rows: np.ndarray, t0_s: float, dt_s: float, rel0_m: np.ndarray,
                rel1_m: np.ndarray) -> np.ndarray:
        """Score one step of ``dt_s`` (> 0) for the runs ``rows`` (their relative
        positions ``(len(rows), 3)`` at either end); returns which of them were
        captured in it (the rows must not be intercepted yet)."""
        closest, capture = step_approach_batch(rel0_m, rel1_m, dt_s, self.capture_radius_m)
        # as min(): a NaN never wins
        self.miss_distance_m[rows] = np.fmin(self.miss_distance_m[rows], closest)
        hit = ~np.isnan(capture)
        self.intercepted[rows[hit]] = True
        self.time_s[rows[hit]] = t0_s + capture[hit]
        return hit
