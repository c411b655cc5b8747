"""Target motion models, in the paper's discrete form (docs/spec/mission-format.md "Expressions").

The target's velocity angles are evaluated at the start of each step ``k`` and held
for that step: ``p(k+1) = p(k) + Ts v_G d(mu_G(k, t_k), varpi_G(k, t_k))`` (eq 2 in
discrete form), ENU. Angle functions are compiled mission expressions, which accept
arrays, so a whole trajectory is computed in one vectorised call. A constant-velocity
target is the special case of constant angles. A waypoint target flies the polyline
``p0 -> w1 -> w2 ...`` at constant speed and holds at the last point; it is sampled
at the steps and moves linearly in between, like the others.

:class:`TargetTrajectory` is what the simulator, the oracle, the target publisher of
the SITL harness and the plots read: ``p[k]`` at ``t = k Ts`` and the velocity held
over ``[t_k, t_k+1)``, extended on demand.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from guidance.frames import direction

AngleFn = Callable[[np.ndarray, np.ndarray], np.ndarray | float]


class TargetTrajectory:
    """The target's positions ``p[k]`` at ``t = k Ts`` (ENU), computed on demand."""

    def __init__(
        self,
        p0_m: np.ndarray,
        speed_m_s: float,
        Ts: float,
        mu_fn: AngleFn | None = None,
        varpi_fn: AngleFn | None = None,
        waypoints_m: Sequence[np.ndarray] = (),
    ) -> None:
        self.Ts = float(Ts)
        self.speed_m_s = float(speed_m_s)
        self._p0 = np.asarray(p0_m, dtype=float)
        self._mu_fn = mu_fn or (lambda k, t: 0.0)
        self._varpi_fn = varpi_fn or (lambda k, t: 0.0)
        self._waypoints = np.array([self._p0, *waypoints_m], dtype=float) if len(
            waypoints_m) else None
        self._p = self._p0[None, :].copy()

    @property
    def n_steps(self) -> int:
        return len(self._p) - 1

    def ensure(self, n_steps: int) -> None:
        """Compute positions up to step ``n_steps`` (inclusive)."""
        have = self.n_steps
        if n_steps <= have:
            return
        n_new = max(n_steps, 2 * have, 64) - have
        k = np.arange(have, have + n_new, dtype=float)
        if self._waypoints is not None:
            p_new = self._polyline(self._waypoints, self.speed_m_s * (k + 1) * self.Ts)
        else:
            t = k * self.Ts
            mu = np.broadcast_to(self._mu_fn(k, t), k.shape)
            varpi = np.broadcast_to(self._varpi_fn(k, t), k.shape)
            if not (np.all(np.isfinite(mu)) and np.all(np.isfinite(varpi))):
                bad = int(k[~(np.isfinite(mu) & np.isfinite(varpi))][0])
                raise ValueError(f"target angle expression is not finite at k = {bad}")
            v = self.speed_m_s * direction(mu, varpi)
            p_new = self._p[-1] + self.Ts * np.cumsum(v, axis=0)
        self._p = np.vstack([self._p, p_new])

    @staticmethod
    def _polyline(w: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Points at arc lengths ``s`` along the polyline through ``w`` (held at its end)."""
        seg = np.diff(w, axis=0)
        seg_len = np.linalg.norm(seg, axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg_len)])
        s = np.minimum(s, cum[-1])
        idx = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
        frac = np.where(seg_len[idx] > 0, (s - cum[idx]) / np.where(seg_len[idx] > 0,
                                                                  seg_len[idx], 1.0), 0.0)
        return w[idx] + frac[:, None] * seg[idx]

    def positions(self, n_steps: int) -> np.ndarray:
        """``p[0..n_steps]``, shape (n_steps + 1, 3)."""
        self.ensure(n_steps)
        return self._p[: n_steps + 1]

    def p_at(self, k: int) -> np.ndarray:
        self.ensure(k + 1)
        return self._p[k]

    def v_at(self, k: int) -> np.ndarray:
        """Velocity held over step ``k``."""
        self.ensure(k + 1)
        return (self._p[k + 1] - self._p[k]) / self.Ts

    def position(self, t_s: float) -> np.ndarray:
        """Continuous position: linear within each step."""
        k = int(np.floor(t_s / self.Ts))
        k = max(k, 0)
        return self.p_at(k) + (t_s - k * self.Ts) * self.v_at(k)
