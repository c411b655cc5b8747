"""Plausibility of the vehicle's own position: a jump no vehicle can make is refused.

On an unsigned link anybody can claim to be the vehicle; the session already takes its
telemetry only from the vehicle's system and component and in stamp order
(:mod:`companion.mavlink.stamp_order`), and :class:`MotionGate` adds the physical bound:
a LOCAL_POSITION_NED sample farther from the last accepted one than
``max_speed_m_s * elapsed + slack_m`` (elapsed on the caller's arrival clock, which no
peer controls) is refused and counted in ``rejected.invalid_values`` (docs/spec/cli.md)
and in the link counters' ``implausible``.

Bounds (documented in docs/safety.md): :data:`MAX_VEHICLE_SPEED_M_S` (60 m/s) is above
any multirotor the companion flies (the mission's speed limits are far lower) and
:data:`POSITION_SLACK_M` (25 m) covers an estimator reset and the jitter of the arrival
clock. The allowance grows with the time since the last accepted sample, so the
genuine vehicle is never locked out for long: after an estimator jump of ``d`` metres
its position is accepted again after at most ``(d - slack) / speed`` seconds.
"""

from __future__ import annotations

import numpy as np

__all__ = ["MAX_VEHICLE_SPEED_M_S", "POSITION_SLACK_M", "MotionGate"]

MAX_VEHICLE_SPEED_M_S = 60.0
POSITION_SLACK_M = 25.0


class MotionGate:
    """Refuse position samples that move faster than a vehicle can."""

    def __init__(self, max_speed_m_s: float = MAX_VEHICLE_SPEED_M_S,
                 slack_m: float = POSITION_SLACK_M) -> None:
        if not (max_speed_m_s > 0.0 and slack_m >= 0.0):
            raise ValueError("max_speed_m_s must be positive and slack_m not negative")
        self.max_speed_m_s = float(max_speed_m_s)
        self.slack_m = float(slack_m)
        self._last_p: np.ndarray | None = None
        self._last_s: float | None = None
        self.refused = 0

    def problem(self, p_m: np.ndarray, now_s: float) -> str | None:
        """Why the sample is impossible, or None; changes nothing (see :meth:`take`)."""
        if self._last_p is None or self._last_s is None:
            return None
        elapsed = max(0.0, now_s - self._last_s)
        jump = float(np.linalg.norm(np.asarray(p_m, dtype=float) - self._last_p))
        allowed = self.max_speed_m_s * elapsed + self.slack_m
        if jump <= allowed:
            return None
        self.refused += 1
        return f"position jumped {jump:.1f} m in {elapsed:.3f} s (at most {allowed:.1f} m)"

    def take(self, p_m: np.ndarray, now_s: float) -> None:
        """The sample was accepted: it is the reference from now on."""
        self._last_p, self._last_s = np.array(p_m, dtype=float), now_s
