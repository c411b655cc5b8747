"""Synchronous arrival: speeds that make several vehicles intercept at one time.

The paper's Theorem 3.2 claims that parallel navigation makes the vehicles of Example 2
arrive together; it proves only that every range decreases, and Example 2 arrives at
about 38, 50 and 90 s (docs/spec/guidance-math.md §8, errata). This module adds what the theorem
promised, as a separate layer: the mission option ``arrival: synchronous``.

Each vehicle keeps its own law and its commanded approach angles; only its commanded
speed ``v`` is chosen, within ``[v_min, v_max]`` (eq 3) and never below the least speed
at which its law is still feasible (so that it keeps its line of sight and approach
angles). Under parallel navigation the relative velocity lies along the LOS ``e``, so
the time to go at speed ``v`` is

    t_go(v) = rho / c(v),    c(v) = -(v_G - v_cmd(v)) . e    (closing speed)

with ``v_cmd(v)`` the law's own command at that speed (so LOS shaping and the law's
fallbacks are included; for the plain vector form ``c(v) = sqrt(v^2 - |g_perp|^2) -
g . e``, §3.1). ``c`` grows with ``v``, so each vehicle can arrive at any time in
``[t_go(v_max), t_go(v_min)]`` (``inf`` where it cannot close at ``v_min``).

The common time is the *latest* of the vehicles' earliest arrivals,
``T = max_i t_go_i(v_max_i)``: the earliest time every vehicle can make, set by the
vehicle that is last at full speed (which flies at ``v_max``); each other vehicle
solves ``t_go_i(v_i) = T`` by bisection. A vehicle that cannot slow down enough
(``t_go_i(v_min_i) < T``) flies at ``v_min`` and the plan is marked infeasible; a
vehicle that cannot close at all flies at ``v_max``. The plan is re-made every step
from the current estimates, so errors of the constant-velocity prediction shrink as
the ranges do. Departure from the paper: none of this is in it.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from guidance.law import Engagement, GuidanceLaw

MEAN_WINDOW_S = 5.0  # the planner's target velocity: mean over this window, s
KEEPING_STEPS = 12  # feasibility bisection: (v_max - v_min) / 4096
ROOT_STEPS = 30  # regula falsi iterations at most (a handful in practice)
ROOT_TOL = 1e-6  # relative tolerance on 1 / t_go
SPEED_TOL_M_S = 1e-6
MIN_CLOSING_M_S = 1e-6


@dataclass(frozen=True)
class ArrivalEntry:
    """One vehicle for the planner: its law, the engagement it is about to evaluate,
    its speed bounds (physical m/s) and the target's mean velocity for the time to go
    beyond this step (None: the engagement's estimate, :class:`MeanMotion`)."""

    law: GuidanceLaw
    engagement: Engagement
    v_min_m_s: float
    v_max_m_s: float
    v_G_mean: np.ndarray | None = None


@dataclass(frozen=True)
class ArrivalPlan:
    t_common_s: float  # the planned common time to go, s (inf: nobody can close)
    speeds_m_s: tuple[float, ...]  # commanded speed per entry
    t_go_s: tuple[float, ...]  # each vehicle's predicted time to go at its speed
    feasible: bool  # every vehicle can make t_common_s within its bounds


def closing_speed(law: GuidanceLaw, eng: Engagement, speed_m_s: float) -> float:
    """``-rho_dot`` under the law's command at ``speed_m_s``, m/s."""
    r = np.asarray(eng.p_G, dtype=float) - np.asarray(eng.p_V, dtype=float)
    rho = float(np.linalg.norm(r))
    if rho == 0.0:
        return math.inf
    v_cmd = law.command(replace(eng, speed_m_s=speed_m_s)).v_cmd
    return float((v_cmd - np.asarray(eng.v_G, dtype=float)) @ (r / rho))


def time_to_go_s(entry: ArrivalEntry, speed_m_s: float) -> float:
    """Predicted time to go at ``speed_m_s`` (inf if it does not close): this step at
    the closing speed of the current estimate, the rest of the range at the closing
    speed of the mean motion. The first part makes the last steps exact; the second
    keeps a dithering target from making the prediction jump."""
    eng = entry.engagement
    rho = float(np.linalg.norm(np.asarray(eng.p_G, dtype=float) - np.asarray(eng.p_V)))
    if rho == 0.0:
        return 0.0
    c_now = closing_speed(entry.law, eng, speed_m_s)
    if c_now * eng.Ts >= rho:
        return rho / c_now
    c_mean = c_now if entry.v_G_mean is None else closing_speed(
        entry.law, replace(eng, v_G=entry.v_G_mean), speed_m_s)
    if c_mean <= MIN_CLOSING_M_S:
        return math.inf
    return eng.Ts + (rho - c_now * eng.Ts) / c_mean


def keeping_speed(entry: ArrivalEntry) -> float:
    """The least speed in ``[v_min, v_max]`` at which the law's command is feasible
    (it can copy the target's perpendicular velocity and the LOS shaping, so the LOS
    and the commanded approach angles hold); ``v_max`` if it never is. Feasibility
    only improves with speed, so bisection finds it (to (v_max - v_min) / 2^12), unless
    the law knows it in closed form (``least_feasible_speed``: the vector form of
    parallel navigation, :meth:`guidance.parallel.ParallelNavigation.least_feasible_speed`)."""
    eng = entry.engagement
    ok = lambda v: entry.law.command(replace(eng, speed_m_s=v)).feasible  # noqa: E731
    lo, hi = entry.v_min_m_s, entry.v_max_m_s
    if ok(lo):
        return lo
    if not ok(hi):
        return hi
    least = getattr(entry.law, "least_feasible_speed", None)
    v = None if least is None else least(eng)
    if v is not None and lo < v < hi:
        v = min(hi, v * (1.0 + 1e-12))  # feasible at it, not only at its limit
        if ok(v):
            return v  # in closed form (the law's own check agrees)
    for _ in range(KEEPING_STEPS):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            hi = mid
        else:
            lo = mid
    return hi


def speed_for_time(entry: ArrivalEntry, t_go_s: float) -> float:
    """The speed in ``[keeping_speed, v_max]`` whose time to go is ``t_go_s``, clipped
    to the bounds: slowing down never costs a vehicle its line of sight.

    ``1 / t_go(v)`` rises with ``v`` (and is 0 where the vehicle cannot close), so the
    root of ``1 / t_go(v) - 1 / t_go_s`` is bracketed and found by regula falsi with
    the Illinois modification (a few law evaluations, not a bisection's twenty)."""
    lo, hi = keeping_speed(entry), entry.v_max_m_s
    if not t_go_s > 0.0:
        return hi  # nothing to wait for
    target = 1.0 / t_go_s

    def h(v: float) -> float:
        t = time_to_go_s(entry, v)
        return (math.inf if t <= 0.0 else 1.0 / t) - target

    h_hi = h(hi)
    if h_hi <= 0.0:
        return hi
    h_lo = h(lo)
    if h_lo >= 0.0:
        return lo
    side = 0
    for _ in range(ROOT_STEPS):
        v = (lo * h_hi - hi * h_lo) / (h_hi - h_lo)
        h_v = h(v)
        if abs(h_v) <= ROOT_TOL * target or hi - lo <= SPEED_TOL_M_S:
            return v
        if h_v > 0.0:
            hi, h_hi = v, h_v
            if side == 1:
                h_lo *= 0.5
            side = 1
        else:
            lo, h_lo = v, h_v
            if side == -1:
                h_hi *= 0.5
            side = -1
    return 0.5 * (lo + hi)


def speed_for_common_time(entry: ArrivalEntry, t_fastest_s: float, t_common_s: float) -> float:
    """An entry's speed in a plan whose common time is ``t_common_s``: ``v_max`` for
    the vehicle that sets it (or cannot make it) and for one that cannot close at all,
    else the speed whose time to go is ``t_common_s``."""
    if not math.isfinite(t_common_s) or not math.isfinite(t_fastest_s) or (
            t_fastest_s >= t_common_s):
        return entry.v_max_m_s
    return speed_for_time(entry, t_common_s)


def common_time_s(entries: Sequence[ArrivalEntry]) -> tuple[float, tuple[float, ...]]:
    """The common time (the latest of the vehicles' earliest arrivals; inf when none
    can close) and each vehicle's earliest arrival."""
    fastest = tuple(time_to_go_s(e, e.v_max_m_s) for e in entries)
    finite = [t for t in fastest if math.isfinite(t)]
    return (max(finite) if finite else math.inf), fastest


def plan_synchronous(entries: Sequence[ArrivalEntry]) -> ArrivalPlan:
    """Speeds for a common arrival (see the module docstring)."""
    if not entries:
        return ArrivalPlan(0.0, (), (), True)
    T, fastest = common_time_s(entries)
    if not math.isfinite(T):
        return ArrivalPlan(math.inf, tuple(e.v_max_m_s for e in entries), fastest, False)
    speeds, t_go = [], []
    feasible = all(math.isfinite(t) for t in fastest)
    for e, t_fast in zip(entries, fastest, strict=True):
        v = speed_for_common_time(e, t_fast, T)
        if not math.isfinite(t_fast):
            speeds.append(v)
            t_go.append(t_fast)
            continue
        t = time_to_go_s(e, v)
        feasible &= t >= T * (1.0 - 1e-4)
        speeds.append(v)
        t_go.append(t)
    return ArrivalPlan(T, tuple(speeds), tuple(t_go), feasible)


class MeanMotion:
    """The target's mean velocity over the last ``window_s`` (displacement / time) from
    its position estimates, per planning vehicle.

    The time to go is a prediction over the whole remaining engagement, so it uses the
    target's mean motion, not its instantaneous velocity: a target that dithers (the
    paper's Examples 1-3 at small T_s, docs/spec/guidance-math.md §8) moves 11 m/s in a new
    direction every step but hardly drifts, and the instantaneous velocity makes every
    vehicle's predicted arrival jump by minutes from one step to the next. The law
    itself still sees the estimate it always did."""

    def __init__(self, window_s: float = MEAN_WINDOW_S) -> None:
        self.window_s = float(window_s)
        self._history: dict[Hashable, deque[tuple[float, np.ndarray]]] = {}

    def velocity(self, key: Hashable, t_s: float, p_G: np.ndarray,
                 v_G: np.ndarray) -> np.ndarray:
        """Record ``p_G`` at ``t_s`` and return the mean velocity over the window (the
        estimate ``v_G`` until the window has filled)."""
        h = self._history.setdefault(key, deque())
        if h and t_s <= h[-1][0]:
            h.clear()  # time went back: a new engagement
        h.append((float(t_s), np.array(p_G, dtype=float)))
        while len(h) > 2 and t_s - h[1][0] >= self.window_s:
            h.popleft()
        t0, p0 = h[0]
        if t_s - t0 < self.window_s - 1e-9:
            return np.asarray(v_G, dtype=float)
        return (np.asarray(p_G, dtype=float) - p0) / (t_s - t0)


class SynchronousPlanner:
    """The stateful planner the simulators hold: :class:`MeanMotion` for the time to
    go, then :func:`plan_synchronous` every step."""

    def __init__(self, window_s: float = MEAN_WINDOW_S) -> None:
        self.motion = MeanMotion(window_s)
        self.last: ArrivalPlan | None = None

    def _smoothed(self, keys: Sequence[Hashable],
                  entries: Sequence[ArrivalEntry]) -> list[ArrivalEntry]:
        out = []
        for key, e in zip(keys, entries, strict=True):
            eng = e.engagement
            v = self.motion.velocity(key, eng.t_s, eng.p_G, eng.v_G)
            out.append(replace(e, v_G_mean=v))
        return out

    def plan(self, keys: Sequence[Hashable], entries: Sequence[ArrivalEntry]) -> ArrivalPlan:
        """Every vehicle's speed (the offline simulator flies them all)."""
        self.last = plan_synchronous(self._smoothed(keys, entries))
        return self.last

    def own_speed(self, keys: Sequence[Hashable], entries: Sequence[ArrivalEntry]) -> float:
        """The speed of ``entries[0]`` only (a companion flies one vehicle: the others
        enter only through the common time), the same as ``plan(...).speeds_m_s[0]``."""
        smoothed = self._smoothed(keys, entries)
        T, fastest = common_time_s(smoothed)
        return speed_for_common_time(smoothed[0], fastest[0], T)
