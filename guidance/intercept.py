"""Capture detection within a step, continuous in time (docs/spec/guidance-math.md §4).

Over one step both bodies move on straight segments, so the relative position is
``r(s) = r0 + s w`` for ``s`` in [0, Ts]. Capture is the first ``s`` with
``|r(s)| = R`` (R > 0: at R = 0 round-off misses the hit); the closest approach of the
step is ``min |r(s)|``.

:func:`step_approach_batch` is the numpy twin of :func:`step_approach` over a batch axis,
for campaigns that fly B runs in lockstep (tested against it run by run).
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


def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row dot products, summed in the order ``a @ b`` sums one pair of 3-vectors."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def step_approach_batch(r0: np.ndarray, r1: np.ndarray, Ts: float,
                        R: float) -> tuple[np.ndarray, np.ndarray]:
    """Batch twin of :func:`step_approach`: ``r0``, ``r1`` are ``(B, 3)``, one ``Ts``, ``R``.

    Returns ``(closest_m, capture_s)``, each ``(B,)``; ``capture_s`` is ``np.nan`` where
    :func:`step_approach` gives ``None``. Row ``b`` equals ``step_approach(r0[b], r1[b],
    Ts, R)`` (``tests/guidance/test_batch_twins.py`` checks it run by run). It exists for campaign
    throughput; the scalar form, with its per-call ``math.*``, is what the one-vehicle
    daemon needs each step.
    """
    r0 = np.asarray(r0, dtype=float)
    w = (np.asarray(r1, dtype=float) - r0) / Ts
    ww = _dot3(w, w)
    rw = _dot3(r0, w)
    rr = _dot3(r0, r0)
    moving = ww > 0.0
    safe_ww = np.where(moving, ww, 1.0)
    s_min = np.where(ww == 0.0, 0.0, np.minimum(np.maximum(-rw / safe_ww, 0.0), Ts))
    r_min = r0 + s_min[:, None] * w
    closest = np.sqrt(_dot3(r_min, r_min))
    disc = rw * rw - ww * (rr - R * R)
    s = (-rw - np.sqrt(np.maximum(disc, 0.0))) / safe_ww
    capture = np.where(closest <= R, np.minimum(np.maximum(s, 0.0), Ts), np.nan)
    capture = np.where(moving, capture, np.nan)
    capture = np.where(rr <= R * R, 0.0, capture)
    return closest, capture
