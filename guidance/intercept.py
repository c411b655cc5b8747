"""Capture detection within a step, continuous in time (guidance-math §4).

Over one step both bodies move on straight segments, so the relative position is
``r(s) = r0 + s w`` for ``s`` in [0, Ts]. Capture is the first ``s`` with
``|r(s)| = R`` (R > 0: at R = 0 round-off misses the hit); the closest approach of the
step is ``min |r(s)|``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StepApproach:
    closest_m: float  # min |r(s)| over the step
    closest_s: float  # where it happens, s into the step
    capture_s: float | None  # first time |r(s)| <= R, s into the step; None if none


def step_approach(r0: np.ndarray, r1: np.ndarray, Ts: float, R: float) -> StepApproach:
    """Relative position ``r0`` at the start and ``r1`` at the end of a step of ``Ts``."""
    r0 = np.asarray(r0, dtype=float)
    w = (np.asarray(r1, dtype=float) - r0) / Ts
    ww = float(w @ w)
    rw = float(r0 @ w)
    rr = float(r0 @ r0)
    s_min = 0.0 if ww == 0.0 else min(max(-rw / ww, 0.0), Ts)
    closest = float(np.linalg.norm(r0 + s_min * w))
    if rr <= R * R:
        return StepApproach(closest, s_min, 0.0)
    capture = None
    if closest <= R and ww > 0.0:
        # |r0 + s w|^2 = R^2, smaller root
        disc = rw * rw - ww * (rr - R * R)
        s = (-rw - math.sqrt(max(disc, 0.0))) / ww
        capture = min(max(s, 0.0), Ts)
    return StepApproach(closest, s_min, capture)
