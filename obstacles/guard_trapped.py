"""The guard's last resorts (:func:`obstacles.avoidance.guard_step`): the escape of a
vehicle inside the inflated margin, and the trapped brake kept inside the floor and the
fence. ``guard`` is an :class:`obstacles.avoidance.Guard` (``Any`` here: that module
imports this one). ENU metres, seconds."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from guidance.limits import FlightState, RateLimits, apply_limits
from obstacles.guard_prefilter import FREE, HIT, UNSURE
from obstacles.guard_search import classify


def kept_in(guard: Any, p_m: np.ndarray, v_flown: np.ndarray, prev: FlightState,
            brake: FlightState, limits: RateLimits, Ts: float, extra_stop_s: float,
            u_prop: np.ndarray, deadline: float) -> tuple[FlightState, bool]:
    """The brake when no candidate is free: ``(flight, certified)``.

    The brake (``v_min`` along the heading, eq 3) if it is free; else, of the
    brake-speed commands along the axes and the guard's sphere of directions, limited
    by eq 3 from ``prev`` (from standstill every direction is reachable), the free one
    closest to the proposed direction ``u_prop`` (certified: a brake that creeps away
    from the obstacle, not into it); else (uncertified) the one whose stop point lies
    deepest inside the floor and the fence. Without the first a vehicle braked next to
    a trunk crept into its margin at ``v_min``; without the second one trapped heading
    down crept under the floor, and one heading at the fence into it (the fence action
    ended the run). The free checks stop at ``deadline``."""
    p = np.asarray(p_m, dtype=float)
    T = Ts + guard.stop_time_s(max(brake.v_m_s, guard.flown_speed(v_flown)), extra_stop_s)
    here = min(guard.keep_in_depth(p), 0.0)

    def depth(fs: FlightState) -> float:
        return float(guard.keep_in_depth(p + fs.velocity * T))

    def free(fs: FlightState) -> bool:  # it brakes from now: no step before its stop
        return bool(guard.step_is_free(p, v_flown, fs.velocity, 0.0, 0.0, extra_stop_s))

    speed = max(brake.v_m_s, 1e-9)
    dirs = np.vstack([np.eye(3), -np.eye(3), guard._sphere])
    turned = [apply_limits(prev, speed * u, limits, Ts)[0] for u in dirs]
    cands = [brake, *sorted(turned, key=lambda f: -float(f.velocity @ u_prop))]
    sure = _classified(guard, p, v_flown, cands, extra_stop_s)
    for f, st in zip(cands, sure, strict=True):
        if time.perf_counter() > deadline:
            break  # out of time: uncertified
        if st != HIT and depth(f) >= here and (st == FREE or free(f)):
            return f, True
    if depth(brake) >= here:
        return brake, False
    best = max(turned, key=depth)
    return (best if depth(best) > depth(brake) else brake), False


def _classified(guard: Any, p: np.ndarray, v_flown: np.ndarray, cands: list[FlightState],
                extra_stop_s: float) -> list[int]:
    """The bulk classification of the brake candidates checked from now (``Ts`` 0, no
    ray ahead); all UNSURE without a prefilter or with too many boxes near."""
    if guard.prefilter is None:
        return [UNSURE] * len(cands)
    V = np.array([f.velocity for f in cands])
    got = classify(guard, p, V, v_flown, guard.check_times_s(V, v_flown, 0.0, extra_stop_s),
                   0.0)
    return [UNSURE] * len(cands) if got is None else [int(x) for x in got]


def best_escape(guard: Any, cands: list[FlightState], p_m: np.ndarray,
                toward: np.ndarray, Ts: float, deadline: float) -> FlightState | None:
    """Inside the margin: the candidate whose step ends with the most clearance (beyond
    the detection range: the most closing speed); the best so far when time runs out."""
    occ, cfg = guard.map, guard.config
    best, best_score = None, -math.inf
    for f in cands:
        if best is not None and time.perf_counter() > deadline:
            break  # out of time: the best escape so far
        v = f.velocity
        score = occ.clearance_m(p_m + v * Ts, max_range_m=cfg.detection_range_m)
        if math.isinf(score):
            score = cfg.detection_range_m + float(v @ toward) * Ts
        if score > best_score:
            best, best_score = f, score
    return best
