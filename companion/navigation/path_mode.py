"""The paper's two modes in the step: parallel navigation or path following (§4).

The paper (§4) says local and global planning must be integrated; it flies parallel
navigation while the collision triangle is free and leaves the rest to the obstacle
step. With a global plan (:mod:`obstacles.planner`, re-planned by
:mod:`companion.navigation.planning`) the step chooses, every step, between

* ``PARALLEL``: the law's command, while the straight segment from the vehicle to the
  plan's goal (the predicted intercept point; without a usable plan, the target) is
  free for the vehicle's sphere (radius ``R`` = body + ``map.safety_margin``);
* ``PATH``: fly at the commanded speed toward a look-ahead point on the plan, while
  that segment is blocked and the plan is OK and fresh;
* ``BRAKE``: zero velocity (eq 3 turns it into ``v_min``), while the segment is blocked
  and no usable plan is there (absent, or older than ``3 / replan_hz``).

The rule, its hysteresis and how it departs from the paper are
docs/spec/guidance-math.md §14. Pure and synchronous: :func:`choose_mode` reads the
plan and the previous mode and returns a :class:`ModeChoice`; the step passes the
command through the same limits (M1/M2) and the collision guard as the law's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from obstacles.occupancy import OccupancyMap
from obstacles.planner import Plan, PlanStatus, segment_free

__all__ = [
    "BACK_TO_PARALLEL_RATIO",
    "LOOKAHEAD_HALVINGS",
    "PATH_SPEED_HALVINGS",
    "STALE_PERIODS",
    "ModeChoice",
    "NavMode",
    "PlanningRule",
    "choose_mode",
    "path_speed_scale",
    "segment_goal",
]

STALE_PERIODS = 3.0  # a plan older than this many re-planning periods is not followed
BACK_TO_PARALLEL_RATIO = 1.05  # from PATH: the plan's rest within 5 % of the straight line
LOOKAHEAD_HALVINGS = 3  # of the look-ahead distance while its chord is not free (cost bound)
PATH_SPEED_HALVINGS = 2  # of the path-following speed while the guard's ray is not free


class NavMode(StrEnum):
    """Which of the two modes the step flew (values: the strings of logs and reports)."""

    PARALLEL = "parallel"  # parallel navigation (the law's command)
    PATH = "path"  # path following (a look-ahead point on the plan)
    BRAKE = "brake"  # no plan / a stale plan while the line of sight is blocked


@dataclass(frozen=True)
class PlanningRule:
    """What the step needs of ``map.planner`` (docs/spec/mission-format.md)."""

    replan_hz: float = 2.0
    lookahead_s: float = 1.0

    @property
    def max_age_s(self) -> float:
        """Older plans are stale: ``STALE_PERIODS`` missed re-plans."""
        return STALE_PERIODS / self.replan_hz


@dataclass(frozen=True)
class ModeChoice:
    """The mode of one step. ``v_cmd``: the command replacing the law's (None: the
    law's); ``toward_m``: the point the guard ranks its candidates toward (None: the
    target); ``los_free``: the collision-triangle segment was free."""

    mode: NavMode
    v_cmd: np.ndarray | None
    toward_m: np.ndarray | None
    los_free: bool


def _usable(plan: Plan | None, t_s: float, rule: PlanningRule) -> bool:
    return (plan is not None and plan.status == PlanStatus.OK
            and t_s - plan.t_s <= rule.max_age_s)


def segment_goal(rule: PlanningRule, plan: Plan | None, t_s: float,
                 target_p_m: np.ndarray) -> np.ndarray:
    """Where the checked segment ends: a usable plan's goal, else the target."""
    if _usable(plan, t_s, rule) and plan is not None:
        return np.asarray(plan.goal_m, dtype=float)
    return np.asarray(target_p_m, dtype=float)


def choose_mode(rule: PlanningRule, occupancy: OccupancyMap, radius_m: float,
                p_V: np.ndarray, target_p_m: np.ndarray, plan: Plan | None,
                prev_mode: NavMode, t_s: float, speed_m_s: float) -> ModeChoice:
    """The mode of this step (docs/spec/guidance-math.md §14).

    The segment checked runs from ``p_V`` to the usable plan's goal, else to the target,
    with :func:`obstacles.planner.segment_free` (the guard's own swept-sphere query).
    Free: ``PARALLEL``, except that a step already in ``PATH`` stays there while the
    plan's remaining length is more than ``BACK_TO_PARALLEL_RATIO`` times the straight
    distance (the plan still bends: the clear line is a glimpse past a corner). Blocked:
    ``PATH`` with a usable plan; a fresh plan that is not OK (the planner proved there is
    no path at the map's resolution, or the start or the goal has no free cell near it)
    hands the step back to the law and the reactive guard (``PARALLEL``), as without a
    planner; no plan or a stale one: ``BRAKE``."""
    usable = _usable(plan, t_s, rule)
    p = np.asarray(p_V, dtype=float)
    goal = segment_goal(rule, plan, t_s, target_p_m)
    free = segment_free(occupancy, p, goal, radius_m)
    if free:
        if prev_mode == NavMode.PATH and usable and plan is not None:
            straight = float(np.linalg.norm(goal - p))
            if plan.remaining_m(p) > BACK_TO_PARALLEL_RATIO * straight:
                return _follow(plan, p, rule, occupancy, radius_m, speed_m_s, free)
        return ModeChoice(NavMode.PARALLEL, None, None, free)
    if usable and plan is not None:
        return _follow(plan, p, rule, occupancy, radius_m, speed_m_s, free)
    if plan is not None and plan.status != PlanStatus.OK and t_s - plan.t_s <= rule.max_age_s:
        return ModeChoice(NavMode.PARALLEL, None, None, free)
    return ModeChoice(NavMode.BRAKE, np.zeros(3), None, free)


def _follow(plan: Plan, p: np.ndarray, rule: PlanningRule, occupancy: OccupancyMap,
            radius_m: float, speed_m_s: float, free: bool) -> ModeChoice:
    """``PATH``: the commanded speed toward the point ``max(speed * lookahead_s, 2 R)``
    along the plan from its point nearest the vehicle. Round a corner the chord to that
    point cuts inside it (pure pursuit's corner cutting, worse with a lagging vehicle),
    so the distance is halved, at most ``LOOKAHEAD_HALVINGS`` times, until the chord is
    free by the guard's own query (else the shortest one is taken and the guard judges
    it). At the plan's end, where that point is the vehicle itself, the law's command."""
    ahead = max(abs(speed_m_s) * rule.lookahead_s, 2.0 * radius_m)
    look = np.asarray(plan.lookahead_point(p, ahead), dtype=float)
    for _ in range(LOOKAHEAD_HALVINGS):
        if segment_free(occupancy, p, look, radius_m):
            break
        ahead *= 0.5
        look = np.asarray(plan.lookahead_point(p, ahead), dtype=float)
    d = look - p
    n = float(np.linalg.norm(d))
    if not (n > 1e-9 and math.isfinite(n)):
        return ModeChoice(NavMode.PATH, None, None, free)
    return ModeChoice(NavMode.PATH, abs(speed_m_s) * d / n, look, free)


def path_speed_scale(occupancy: OccupancyMap, radius_m: float, p_V: np.ndarray,
                     v_cmd: np.ndarray, reach_s: Callable[[float], float],
                     range_m: float) -> float:
    """The factor (1, 1/2 or 1/4) path following's speed is cut by in clutter: the
    largest for which the ray ``reach_s(speed)`` of flight along ``v_cmd`` (capped at
    ``range_m``, the detection range) is free. ``reach_s`` is the guard's own at that
    speed (step + stop time + the time to turn away,
    :meth:`obstacles.avoidance.Guard.ahead_s`), so
    a command on a plan that turns just beyond its look-ahead point is not refused by
    the guard for a trunk it would never reach; at most ``PATH_SPEED_HALVINGS`` + 1
    checks of the guard's query."""
    p = np.asarray(p_V, dtype=float)
    v = np.asarray(v_cmd, dtype=float)
    speed = float(np.linalg.norm(v))
    if not speed > 0.0:
        return 1.0
    scale = 1.0
    for _ in range(PATH_SPEED_HALVINGS):
        length = min(scale * speed * reach_s(scale * speed), range_m)
        if segment_free(occupancy, p, p + v * (length / speed), radius_m):
            return scale
        scale *= 0.5
    return scale
