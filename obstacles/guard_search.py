"""The guard's candidate walk in bulk (:func:`obstacles.avoidance.search_prefiltered`):
the same order and the same answers as the scalar walk, with the checks done by
:mod:`obstacles.guard_prefilter` and the scalar limiter called only where needed.

Order. The candidates are ranked by their batch scores (``apply_limits_batch``
velocities, which agree with the scalar limiter to 1e-12). Runs of candidates whose
batch scores are within ``1e-9`` of their neighbour form *tie groups*; only inside a
group can the scalar order differ, so a group is re-ranked by the scalar limiter and
score (stable: equal scores keep the candidate order, as Python's ``sorted`` does)
when it matters: when one of its members is about to be taken, or when the group
straddles a tier's budget. Candidates before the group in the walk are not free
whatever the order inside it, so re-ranking the group and walking it again from its
start gives the scalar walk's choice. Symmetric candidates (a flight-path angle and
its negative, toward a target at the same height) tie exactly and often; resolving
groups only when reached keeps the scalar calls to a few per step.

Cost only (never the answers): the first bulk call classifies :data:`CHUNKS` ``[0]``
candidates, or the whole tier when the previous step walked past them (at a trap
every candidate is hit, and one call is cheaper than two).

Bounded: at most ``len(tiers)`` passes over at most the tier budgets, each group
re-ranked once; the deadline is checked before every candidate, as the scalar walk.
"""

from __future__ import annotations

import bisect
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from guidance.limits import FlightState, RateLimits, apply_limits
from obstacles.guard_prefilter import FREE, HIT, UNSURE, fan_capsules

__all__ = ["CHUNKS", "TIE_REL", "classify", "search_bulk"]

CHUNKS = (16,)  # candidates classified per bulk call: [0, 16), then the rest of the tier
TIE_REL = 1e-9  # batch scores this close (relative, floor 1) may be in either order
_UNSEEN = 2


def _groups(score: np.ndarray, order: np.ndarray) -> list[int]:
    """Tie-group number of each position of ``order`` (equal for neighbours whose
    scores are within :data:`TIE_REL`)."""
    s = score[order]
    tie = np.abs(np.diff(s)) <= TIE_REL * np.maximum(1.0, np.abs(s[1:]))
    return np.concatenate([[0], np.cumsum(~tie)]).tolist()


def classify(guard: Any, p_m: np.ndarray, V: np.ndarray, v_flown: np.ndarray,
             T: np.ndarray, look: float) -> np.ndarray | None:
    """The prefilter's FREE / HIT / UNSURE for setpoints ``V`` checked over ``T`` (per
    row) and ``look`` more, as :meth:`Guard.step_is_free` would check them one by one;
    None when too many boxes are near."""
    cfg = guard.config
    return guard.prefilter.classify(p_m, fan_capsules(V, v_flown, T, look, cfg.radius_m,
                                                      cfg.detection_range_m, cfg.lagged))


def search_bulk(guard: Any, p_m: np.ndarray, v_flown: np.ndarray, prev: FlightState,
                limits: RateLimits, Ts: float, cmds: np.ndarray, V: np.ndarray,
                score: np.ndarray, rank: Callable[[FlightState], float],
                tiers: tuple[tuple[float, int], ...], extra_stop_s: float,
                deadline: float) -> tuple[FlightState | None, FlightState, int] | None:
    """``(best or None, brake, checked)`` as :func:`obstacles.avoidance._search`
    returns it, or ``None`` when the prefilter declined (too many boxes near)."""
    K = len(cmds)
    exact: dict[int, FlightState] = {}

    def state(i: int) -> FlightState:  # the scalar limiter's candidate i (K: the brake)
        if i not in exact:
            exact[i] = apply_limits(prev, cmds[i] if i < K else np.zeros(3), limits, Ts)[0]
        return exact[i]

    order = np.argsort(-score, kind="stable").tolist()
    grp = _groups(score, np.asarray(order))
    resolved: set[int] = set()

    def resolve(pos: int) -> int:
        """Re-rank the tie group at ``pos`` by the scalar score; its first position."""
        g = grp[pos]
        g0, g1 = bisect.bisect_left(grp, g), bisect.bisect_right(grp, g)
        if g not in resolved:
            resolved.add(g)
            order[g0:g1] = sorted(order[g0:g1], key=lambda i: (-rank(state(i)), i))
        return g0

    for _, budget in tiers:  # a group across a budget decides who is inside it
        if 0 < budget < K and grp[budget - 1] == grp[budget]:
            resolve(budget)
    pf, T = guard.prefilter, guard.check_times_s(V, v_flown, Ts, extra_stop_s)
    # the last step walked past the first chunk (at a trap): classify whole tiers at once
    chunks = CHUNKS if pf.last_reach < CHUNKS[0] else ()
    best, checked = None, 1
    for tier, (look, budget) in enumerate(tiers):
        n = min(budget, K)
        st = np.full(K, _UNSEEN, dtype=np.int8)
        free_cache: dict[int, bool] = {}
        pos = 0
        while pos <= n:
            if time.perf_counter() > deadline:
                break  # out of time: the brake, uncertified ("trapped")
            checked += 1
            if pos == n:
                # the brake brakes from now: its stop, not a step and then the stop
                if guard.step_is_free(p_m, v_flown, state(K).velocity, 0.0, look, extra_stop_s):
                    best = state(K)
                break
            i = order[pos]
            if st[i] == _UNSEEN:  # classify the chunk from here
                ids = order[pos:min(n, next((c for c in chunks if c > pos), n))]
                got = classify(guard, p_m, V[ids], v_flown, T[ids], look)
                if got is None and tier == 0 and pos == 0:
                    return None
                st[ids] = UNSURE if got is None else got
            if st[i] == HIT:
                pos += 1
                continue
            g = grp[pos]
            if g not in resolved and ((pos + 1 < len(grp) and grp[pos + 1] == g)
                                      or (pos > 0 and grp[pos - 1] == g)):
                g0 = resolve(pos)  # the scalar order inside the group; walk it again
                checked -= pos - g0 + 1
                pos = g0
                continue
            if i not in free_cache:
                free_cache[i] = bool(st[i] == FREE) or guard.step_is_free(
                    p_m, v_flown, state(i).velocity, Ts, look, extra_stop_s)
            if free_cache[i]:
                best = state(i)
                break
            pos += 1
        if tier == 0:
            pf.last_reach = pos
        if best is not None or time.perf_counter() > deadline:
            break
    return best, state(K), checked
