"""The collision guard: the last thing in the navigation step (paper §4.2, eq 27).

The paper proposes the next position from the guidance velocity and, when it falls in
an occupied cell, moves to the nearest empty cell instead, resuming parallel
navigation once the obstacle is passed. docs/spec/guidance-math.md §13 corrects two things, and so
does this module (deliberate departures from the paper):

* **Swept volume, not the end cell.** A step is checked as the vehicle's sphere
  (body radius + ``map.safety_margin``) swept along the whole step, a capsule, so a
  fast vehicle cannot tunnel through a thin wall. When the vehicle's velocity lags the
  setpoint (a first-order lag or an acceleration bound: the harness, a real
  autopilot) the path over the step lies in the triangle spanned by the current
  velocity and the setpoint (``p(t) = p + a(t) v_sp + b(t) v_0`` with
  ``a, b >= 0``, ``a + b = t``); it is covered by a fan of capsules from ``p`` to
  points spaced along the far edge, inflated by the largest distance a point between
  two neighbouring rays can have from both (a bound by convexity of the distance to a
  segment; zero when the triangle is degenerate).
* **A choice, not a jump.** When the proposed step is not free, candidate velocities
  around it *within the M1/M2 limits of eq 3* (angles within ``M Ts`` of the flown
  ones; any direction from standstill, where eq 3 leaves the angles free) and at
  lower speeds are tried; the free one with the most closing speed toward the target
  wins (ties: the one closest to the guidance command, then to the side chosen
  last time, so the vehicle does not dither at a wall). When none is free it brakes
  (``v_min``: eq 3 lets speed change at once; from there every direction is
  reachable). Guidance resumes by itself: the proposed step is taken as soon as it is
  free again.

Beyond the step, each candidate must also leave room to stop: the capsule is extended
by the flight the vehicle needs to brake from the candidate's speed
(:mod:`obstacles.braking`, plus ``stop_time_s`` of delay), capped at
``detection_range_m``; obstacles
farther than that never alter guidance. The floor of the workspace (``map.bounds`` z
min) is the ground: a vehicle above it never dives below it (under a wall). A vehicle
already inside the inflated margin
(it started there, or was pushed) *escapes*: the candidate that gains the most
clearance is taken.

Pure and synchronous: :func:`guard_step` takes the map and returns a
:class:`GuardDecision`. ENU metres, seconds.
"""

from __future__ import annotations

import functools
import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from guidance.frames import direction
from guidance.limits import (
    FlightBatch,
    FlightState,
    RateLimits,
    apply_limits,
    apply_limits_batch,
    at_standstill,
)
from obstacles.braking import BrakeModel
from obstacles.guard_prefilter import MAX_FAN, GuardPrefilter, norm_rows
from obstacles.guard_search import search_bulk
from obstacles.guard_trapped import best_escape, kept_in
from obstacles.occupancy import OccupancyMap


class GuardAction(StrEnum):
    """What the guard did with a step (:class:`GuardDecision`); the values are the
    strings of the logs and reports. ``NONE``: the step had no guard (no map)."""

    NONE = "none"
    CLEAR = "clear"
    AVOID = "avoid"
    BRAKE = "brake"
    ESCAPE = "escape"
    TRAPPED = "trapped"


ACTIONS: tuple[GuardAction, ...] = (GuardAction.CLEAR, GuardAction.AVOID, GuardAction.BRAKE,
                                    GuardAction.ESCAPE, GuardAction.TRAPPED)
SIDE_WEIGHT = 0.02  # keep sliding the way the last avoidance went (no dithering at a wall)
LATERAL_WEIGHT = 0.0  # > 0 slides slowly along walls (tried 0.2: more dead ends)
CLEAR_CHECKS = 32  # candidates tried for a step clear ahead, best ranked first
SAFE_CHECKS = 96  # then for a step that is merely safe
# the time to turn away, x 1 / M: a quarter turn at the turn radius v / M reaches v / M
# forward (was pi / 2, the quarter turn's duration: a third too long a ray)
TURN_AHEAD = 1.0
_MAX_FAN = MAX_FAN  # capsules in a lag fan at most (the inflation grows instead)


def _point_segment_distance(x: np.ndarray, e: np.ndarray) -> float:
    """Distance from point ``x`` to the segment from the origin to ``e``."""
    ee = float(e @ e)
    t = 0.0 if ee == 0.0 else min(max(float(x @ e) / ee, 0.0), 1.0)
    return float(np.linalg.norm(x - t * e))


@functools.cache
def _linspace(n: int) -> tuple[float, ...]:
    """``np.linspace(-1, 1, n)`` as Python floats (the same values)."""
    return tuple(float(x) for x in np.linspace(-1.0, 1.0, n))


def _fibonacci_directions(n: int) -> np.ndarray:
    """``n`` unit vectors spread evenly over the sphere (golden-angle spiral)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


@dataclass(frozen=True)
class GuardConfig:
    """How one vehicle is guarded.

    ``radius_m``: body radius + ``map.safety_margin``. ``brake``: how the vehicle
    brakes (:class:`~obstacles.braking.BrakeModel`; the default, the paper's ideal
    vehicle, stops at once); each check is extended by the flight it needs to stop
    from the step's speed, plus ``stop_time_s`` (a delay before the brake takes hold,
    e.g. the daemon's loop); what a link adds on top of it is measured while flying
    and given to each step (``extra_stop_s``). ``lagged``:
    check the lag fan between the flown velocity and the setpoint. ``n_angle``:
    candidates per angle axis within the rate limits; ``n_sphere``: directions tried
    when the angles are free.
    """

    radius_m: float
    detection_range_m: float = 30.0
    stop_time_s: float = 0.0
    brake: BrakeModel = field(default_factory=BrakeModel)
    lagged: bool = False
    n_angle: int = 5
    n_sphere: int = 48
    speed_fractions: tuple[float, ...] = (1.0, 0.5)
    # wall-clock budget of one step's candidate search, s (None: the check counts only).
    # The daemon sets it below its loop period: a setpoint late by a long search is
    # worse than a brake (the autopilot's offboard-loss failsafe would take over)
    time_budget_s: float | None = None
    # check the candidates in bulk (obstacles.guard_prefilter; same decisions, less time)
    prefilter: bool = True
    # the box ((x, y, z) min, max) the vehicle's centre keeps to besides the map's floor
    # (the mission's geofence): a vehicle inside never leaves it. None: the floor only
    keep_in_m: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.radius_m) and self.radius_m > 0.0):
            raise ValueError(f"radius_m must be > 0, not {self.radius_m}")
        if not self.detection_range_m > 0.0:
            raise ValueError(f"detection_range_m must be > 0, not {self.detection_range_m}")


@dataclass(frozen=True)
class GuardDecision:
    """What the guard sends. ``action``: ``clear`` (the proposed step as is), ``avoid``
    (another candidate), ``brake`` (slow to ``v_min``), ``escape`` (inside the margin:
    the candidate gaining most clearance), ``trapped`` (nothing free: braking anyway).
    ``checked``: candidates tried."""

    flight: FlightState
    action: GuardAction
    checked: int

    @property
    def v_setpoint(self) -> np.ndarray:
        return self.flight.velocity


class Guard:
    """The map and a vehicle's :class:`GuardConfig`; :meth:`step` is :func:`guard_step`."""

    def __init__(self, occupancy: OccupancyMap, config: GuardConfig) -> None:
        self.map = occupancy
        self.config = config
        self._sphere = _fibonacci_directions(config.n_sphere)
        self._side: np.ndarray | None = None  # unit direction of the last avoidance
        self._floor_m = float(np.asarray(occupancy.bounds_m, dtype=float)[0, 2])
        fence = config.keep_in_m
        self._fence = None if fence is None else np.asarray(fence, dtype=float)
        self.prefilter = (GuardPrefilter(occupancy, self._fence)
                          if config.prefilter else None)

    def stop_time_s(self, speed_m_s: float, extra_stop_s: float = 0.0) -> float:
        """The stop time of a step at ``speed_m_s``: the flight braking takes, as time
        at that speed (:meth:`~obstacles.braking.BrakeModel.stop_time_s`), plus the
        configured delay and ``extra_stop_s``, what the link adds (measured by the
        caller, e.g. the daemon's round trip)."""
        cfg = self.config
        return cfg.brake.stop_time_s(speed_m_s) + cfg.stop_time_s + extra_stop_s

    def stop_times_s(self, speed_m_s: np.ndarray, extra_stop_s: float = 0.0) -> np.ndarray:
        """:meth:`stop_time_s` of each element, the same floats."""
        cfg = self.config
        return cfg.brake.stop_times_s(speed_m_s) + cfg.stop_time_s + extra_stop_s

    def flown_speed(self, v_flown: np.ndarray) -> float:
        """The flown speed the stop time must cover: ``|v_flown|`` where the vehicle
        lags its setpoints, else 0 (it flies the new setpoint at once)."""
        return float(np.linalg.norm(v_flown)) if self.config.lagged else 0.0

    def check_times_s(self, V: np.ndarray, v_flown: np.ndarray, Ts: float,
                      extra_stop_s: float = 0.0) -> np.ndarray:
        """Each row of ``V``'s ``T`` of :meth:`step_is_free` (``Ts`` + the stop time at
        the faster of it and the flown velocity), the same floats, for the bulk checks."""
        speed = np.maximum(norm_rows(V), self.flown_speed(v_flown))
        return Ts + self.stop_times_s(speed, extra_stop_s)

    def step_is_free(self, p_m: np.ndarray, v_flown: np.ndarray, v_sp: np.ndarray,
                     Ts: float, ahead_s: float = 0.0, extra_stop_s: float = 0.0) -> bool:
        """Is the swept volume of one step and the stop margin after it free, and the
        setpoint's ray for ``ahead_s`` more seconds (capped at the detection range)?

        Ideal vehicle: one capsule along ``v_sp``. Lagged vehicle: the path while the
        setpoint is held for ``T = Ts + stop time`` (:meth:`stop_time_s` at the faster
        of ``v_sp`` and ``v_flown``, :meth:`flown_speed`) lies in the triangle
        ``p + a v_sp + b v_flown`` (``a, b >= 0``, ``a + b <= T``), covered by a fan of
        inflated capsules (module notes); then the ray along ``v_sp``."""
        cfg, occ = self.config, self.map
        r = cfg.radius_m
        speed = float(np.linalg.norm(v_sp))
        T = Ts + self.stop_time_s(max(speed, self.flown_speed(v_flown)), extra_stop_s)
        reach_s = T + ahead_s
        if speed * reach_s > cfg.detection_range_m:
            reach_s = max(T, cfg.detection_range_m / speed)
        inside = self._above_floor(p_m)
        if inside and not self._above_floor(p_m + v_sp * reach_s):
            return False
        fenced = self._in_fence(p_m)
        if fenced and not self._in_fence(p_m + v_sp * T):
            return False
        if occ.sweep_hits(p_m, p_m + v_sp * reach_s, r):
            return False
        if cfg.lagged:
            dv = np.asarray(v_flown, dtype=float) - v_sp
            edge = float(np.linalg.norm(dv)) * T
            if edge > 1e-9:
                n = min(_MAX_FAN, max(1, math.ceil(edge / r)))
                ends = [T * (v_sp + (j / n) * dv) for j in range(n + 1)]  # relative to p
                # a point between rays j and j+1 is within d1 d2 / (d1 + d2) of one of
                # them, d1 = dist(E_j+1, ray j), d2 = dist(E_j, ray j+1): the distance to
                # a segment is convex, so on the far edge it is <= s d1 resp. (1 - s) d2,
                # and min(s d1, (1 - s) d2) <= d1 d2 / (d1 + d2); zero when degenerate
                gap = 0.0
                for a, b in itertools.pairwise(ends):
                    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
                    if float(np.linalg.norm(np.cross(a, b))) <= 1e-9 * max(na * nb, 1e-12):
                        continue  # collinear: the far edge lies on the two rays
                    d1, d2 = _point_segment_distance(b, a), _point_segment_distance(a, b)
                    if d1 > 0.0 and d2 > 0.0:
                        gap = max(gap, d1 * d2 / (d1 + d2))
                infl = r + gap
                for e in ends[1:]:  # ends[0] is the ray along v_sp, checked above
                    if inside and not self._above_floor(p_m + e):
                        return False
                    if fenced and not self._in_fence(p_m + e):
                        return False
                    if occ.sweep_hits(p_m, p_m + e, infl):
                        return False
        return True

    def _above_floor(self, p_m: np.ndarray) -> bool:
        """Above the workspace's floor (``map.bounds`` z min, the ground): a vehicle
        above it never goes below it, where the map knows nothing (a wall standing on
        the ground is not to be passed underneath), for the step and the ray ahead. The
        other faces of the bounds are open: the map is blank beyond them, as the
        docs/spec/mission-format.md default bounds intend."""
        return bool(p_m[2] >= self._floor_m)

    def keep_in_depth(self, p_m: np.ndarray) -> float:
        """How far ``p_m`` is inside the floor and the fence (m; negative outside)."""
        d = float(p_m[2]) - self._floor_m
        f = self._fence
        if f is not None:
            d = min(d, float(np.min(p_m - f[0])), float(np.min(f[1] - p_m)))
        return d

    def _in_fence(self, p_m: np.ndarray) -> bool:
        """Inside the keep-in box (the geofence; always, without one). A vehicle inside
        it keeps to it for the step and its stop (the swept step, the lag fan and the
        stop margin, not the ray ahead: at a fence it may stop, not only turn)."""
        f = self._fence
        if f is None:
            return True
        return bool(np.all(p_m >= f[0]) and np.all(p_m <= f[1]))

    def ahead_s(self, limits: RateLimits, speed_m_s: float, extra_stop_s: float = 0.0,
                Ts: float = 0.0, within_m: float = math.inf) -> float:
        """How far ahead a step at ``speed_m_s`` should be clear to turn away in time: a
        quarter turn at the slower of M1, M2 (0 when turns are instant), and at least
        the stop time; but not beyond ``within_m``, the distance to the point the step
        heads for (the target, the plan's look-ahead point), which the vehicle reaches
        or turns at first (the step and its stop are always checked, ``Ts``: the step)."""
        m = min(limits.M1_rad_s, limits.M2_rad_s)
        turn = 0.0 if math.isinf(m) or m <= 0.0 else TURN_AHEAD / m
        stop = self.stop_time_s(speed_m_s, extra_stop_s)
        ahead = max(turn, stop)
        v = abs(float(speed_m_s))
        if v > 0.0 and math.isfinite(within_m):
            ahead = min(ahead, max(within_m / v - (Ts + stop), 0.0))
        return ahead

    def _commands(self, prev: FlightState, proposed: FlightState, limits: RateLimits,
                  Ts: float, toward: np.ndarray) -> np.ndarray:
        """The commanded velocities of the candidates, ``(K, 3)``, around the proposed
        one: the directions reachable in one step per eq 3 times the speeds tried."""
        cfg = self.config
        speeds = sorted({max(f * proposed.v_m_s, limits.v_min_m_s * 1.0001)
                         for f in cfg.speed_fractions}, reverse=True)
        free_angles = at_standstill(prev, limits) or (
            math.isinf(limits.M1_rad_s) and math.isinf(limits.M2_rad_s))
        dirs: list[Any] = [direction(proposed.mu_rad, proposed.varpi_rad)]
        if free_angles:
            dirs.extend(self._sphere)
            dirs.append(toward)
        else:
            # the M1 / M2 grid; guidance.frames.direction written out with math.* (the
            # same floats, bit for bit, without a numpy call per direction)
            lin = _linspace(max(cfg.n_angle, 2))
            dmu = limits.M1_rad_s * Ts if math.isfinite(limits.M1_rad_s) else math.pi
            dvp = limits.M2_rad_s * Ts if math.isfinite(limits.M2_rad_s) else math.pi
            half = math.pi / 2
            for a in lin:
                mu = min(max(prev.mu_rad + a * dmu, -half), half)
                cm, sm = math.cos(mu), math.sin(mu)
                for b in lin:
                    vp = prev.varpi_rad + b * dvp
                    dirs.append((cm * math.cos(vp), cm * math.sin(vp), sm))
        d = np.array(dirs, dtype=float)
        sp = np.array(speeds, dtype=float)
        return (d[:, None, :] * sp[None, :, None]).reshape(-1, 3)

    def _candidates(self, prev: FlightState, proposed: FlightState, limits: RateLimits,
                    Ts: float, toward: np.ndarray) -> list[FlightState]:
        """Velocities reachable in one step per eq 3, around the proposed one (the
        limited :meth:`_commands`); the last is the brake (``v_min``)."""
        out = [apply_limits(prev, c, limits, Ts)[0]
               for c in self._commands(prev, proposed, limits, Ts, toward)]
        out.append(apply_limits(prev, np.zeros(3), limits, Ts)[0])
        return out

    def step(self, p_m: np.ndarray, v_flown: np.ndarray, prev: FlightState,
             proposed: FlightState, limits: RateLimits, Ts: float,
             target_p_m: np.ndarray, extra_stop_s: float = 0.0) -> GuardDecision:
        return guard_step(self, p_m, v_flown, prev, proposed, limits, Ts, target_p_m,
                          extra_stop_s)


def guard_step(guard: Guard, p_m: np.ndarray, v_flown: np.ndarray, prev: FlightState,
               proposed: FlightState, limits: RateLimits, Ts: float,
               target_p_m: np.ndarray, extra_stop_s: float = 0.0) -> GuardDecision:
    """Check the proposed (already rate-limited) setpoint; replace it if it collides.

    ``prev``: the flight state the limiter started from (the last setpoint);
    ``v_flown``: the vehicle's actual velocity (for the lag fan); ``target_p_m``: the
    estimated target position (closing speed is measured toward it);
    ``extra_stop_s``: stop time this step adds to the configured one (the link's
    measured delay, :meth:`Guard.stop_time_s`).

    Two tiers: a step is *safe* when its own swept volume and the stop margin are free
    (only safe steps are ever returned, except ``trapped``); it is *clear* when it is
    also free for :meth:`Guard.ahead_s` more (the time to turn away). The proposed step
    is kept when clear; otherwise the safe candidate with the best score wins: clear
    ones first, then closing speed toward the target, then closeness to the command
    and to the side taken last time. With :attr:`GuardConfig.prefilter` the candidates
    are generated, ranked and checked in bulk (:mod:`obstacles.guard_prefilter`), with
    the same answers."""
    deadline = (math.inf if guard.config.time_budget_s is None
                else time.perf_counter() + guard.config.time_budget_s)
    p_m = np.asarray(p_m, dtype=float)
    v_flown = np.asarray(v_flown, dtype=float)
    goal = float(np.linalg.norm(np.asarray(target_p_m, dtype=float) - p_m))
    ahead = guard.ahead_s(limits, proposed.v_m_s, extra_stop_s, Ts, goal)
    if guard.step_is_free(p_m, v_flown, proposed.velocity, Ts, ahead, extra_stop_s):
        return GuardDecision(proposed, GuardAction.CLEAR, 1)

    occ, cfg = guard.map, guard.config
    los = np.asarray(target_p_m, dtype=float) - p_m
    rng = float(np.linalg.norm(los))
    toward = los / rng if rng > 0.0 else direction(proposed.mu_rad, proposed.varpi_rad)
    v_prop = proposed.velocity
    u_prop = v_prop / max(float(np.linalg.norm(v_prop)), 1e-12)
    if occ.sweep_hits(p_m, p_m, cfg.radius_m):  # inside the margin: escape
        cands = guard._candidates(prev, proposed, limits, Ts, toward)
        best = best_escape(guard, cands, p_m, toward, Ts, deadline)
        if best is None:
            return _brake(guard, (p_m, v_flown, prev, cands[-1], limits, Ts, extra_stop_s,
                                  u_prop, deadline), 1 + len(cands))
        return GuardDecision(best, GuardAction.ESCAPE, 1 + len(cands))
    # the best CLEAR_CHECKS candidates must be clear ahead, else the best SAFE_CHECKS
    # merely safe (a bounded cost per step: the daemon's loop), else the brake
    tiers = (((ahead, CLEAR_CHECKS), (0.0, SAFE_CHECKS)) if ahead > 0.0
             else ((0.0, SAFE_CHECKS),))
    args = (p_m, v_flown, prev, proposed, limits, Ts, toward, u_prop, tiers, extra_stop_s,
            deadline)
    found = None if guard.prefilter is None else search_prefiltered(guard, *args)
    best, brake, checked = _search(guard, *args) if found is None else found
    if best is brake:
        return GuardDecision(brake, GuardAction.BRAKE, checked)
    if best is not None:
        guard._side = best.velocity / max(best.v_m_s, 1e-12)
        return GuardDecision(best, GuardAction.AVOID, checked)
    return _brake(guard, (p_m, v_flown, prev, brake, limits, Ts, extra_stop_s, u_prop,
                          deadline), checked)


def _brake(guard: Guard, args: tuple[Any, ...], checked: int) -> GuardDecision:
    """Nothing free: :func:`~obstacles.guard_trapped.kept_in`'s brake, ``brake`` when
    it certified one (a free creep at ``v_min``), else ``trapped``."""
    flight, certified = kept_in(guard, *args)
    return GuardDecision(flight, GuardAction.BRAKE if certified else GuardAction.TRAPPED,
                         checked)


def _rank_key(guard: Guard, toward: np.ndarray, u_prop: np.ndarray
              ) -> Callable[[FlightState], float]:
    """The score a candidate would have: closing speed toward the target, then
    closeness to the command and to the side taken last time (:func:`rank_batch`)."""
    side_u = guard._side

    def rank(f: FlightState) -> float:
        v = f.velocity
        u = v / max(f.v_m_s, 1e-12)
        side = 0.0 if side_u is None else float(u @ side_u)
        closing = float(v @ toward)
        lateral = math.sqrt(max(f.v_m_s * f.v_m_s - closing * closing, 0.0))
        return (closing - LATERAL_WEIGHT * lateral + 0.05 * f.v_m_s * float(u @ u_prop)
                + SIDE_WEIGHT * f.v_m_s * side)

    return rank


def rank_batch(V: np.ndarray, speed: np.ndarray, toward: np.ndarray, u_prop: np.ndarray,
               side_u: np.ndarray | None) -> np.ndarray:
    """:func:`_rank_key`'s score for rows ``V`` (``(K, 3)``) of speeds ``speed``."""
    u = V / np.maximum(speed, 1e-12)[:, None]
    side = 0.0 if side_u is None else u @ side_u
    closing = V @ toward
    lateral = np.sqrt(np.maximum(speed * speed - closing * closing, 0.0))
    return (closing - LATERAL_WEIGHT * lateral + 0.05 * speed * (u @ u_prop)
            + SIDE_WEIGHT * speed * side)


def _search(guard: Guard, p_m: np.ndarray, v_flown: np.ndarray, prev: FlightState,
            proposed: FlightState, limits: RateLimits, Ts: float, toward: np.ndarray,
            u_prop: np.ndarray, tiers: tuple[tuple[float, int], ...], extra_stop_s: float,
            deadline: float) -> tuple[FlightState | None, FlightState, int]:
    """The candidate search one step at a time: ``(best or None, brake, checked)``.
    Rank every candidate; per tier take the first that is free for the tier's look
    ahead, else the brake if that is."""
    cands = guard._candidates(prev, proposed, limits, Ts, toward)
    brake = cands[-1]
    ranked = sorted(cands[:-1], key=_rank_key(guard, toward, u_prop), reverse=True)
    best, checked = None, 1
    for look, budget in tiers:
        for f in [*ranked[:budget], brake]:
            if time.perf_counter() > deadline:
                break  # out of time: the brake, uncertified ("trapped")
            checked += 1
            # the brake brakes from now: its stop, not a step and then the stop
            ts = 0.0 if f is brake else Ts
            if guard.step_is_free(p_m, v_flown, f.velocity, ts, look, extra_stop_s):
                best = f
                break
        if best is not None or time.perf_counter() > deadline:
            break
    return best, brake, checked


def search_prefiltered(guard: Guard, p_m: np.ndarray, v_flown: np.ndarray,
                       prev: FlightState, proposed: FlightState, limits: RateLimits,
                       Ts: float, toward: np.ndarray, u_prop: np.ndarray,
                       tiers: tuple[tuple[float, int], ...], extra_stop_s: float,
                       deadline: float) -> tuple[FlightState | None, FlightState, int] | None:
    """:func:`_search` in bulk, with its answers (``None``: too many boxes near, do it the
    scalar way).

    The candidates are limited by :func:`guidance.limits.apply_limits_batch` and ranked
    by :func:`rank_batch`; :func:`obstacles.guard_search.search_bulk` walks them in the
    scalar order (near ties re-ranked by the scalar limiter and score), classifying
    them in chunks with :mod:`obstacles.guard_prefilter`; an ``UNSURE`` one, and the
    brake, are checked by :meth:`Guard.step_is_free`. The state returned is always the
    scalar limiter's."""
    cmds = guard._commands(prev, proposed, limits, Ts, toward)
    one = np.ones(len(cmds))
    batch, _ = apply_limits_batch(FlightBatch(prev.v_m_s * one, prev.mu_rad * one,
                                              prev.varpi_rad * one, prev.turn_sign * one),
                                  cmds, limits, Ts)
    V = batch.velocity
    score = rank_batch(V, batch.v_m_s, toward, u_prop, guard._side)
    return search_bulk(guard, p_m, v_flown, prev, limits, Ts, cmds, V, score,
                       _rank_key(guard, toward, u_prop), tiers, extra_stop_s, deadline)
