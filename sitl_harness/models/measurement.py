"""The target measurement model (docs/spec/mission-format.md ``target.measurement``), pure numpy.

Shared by the offline simulator and the SITL target publisher, so both see the same
numbers. Measurements are taken on a fixed grid of engagement time, sample ``n`` at
``t_n = n * period_s`` with ``period_s = 1 / rate_hz`` (or the mission's sample time
when ``rate_hz`` is not given: "every step"). Sample ``n`` is::

    p_n = p_G(t_n) + position_sigma * w_p      w_p, w_v ~ N(0, I_3)
    v_n = v_G(t_n) + velocity_sigma * w_v      position_cov_diag = position_sigma^2 (1, 1, 1)

and there is no sample while ``start <= t_n <= end`` for a dropout ``[start, end]``.
``p_G`` is :meth:`TargetTrajectory.position` (continuous) and ``v_G`` the velocity held
over the step containing ``t_n`` (:meth:`TargetTrajectory.v_at`), all ENU.

Reproducible per seed, whatever order or rate samples are asked for: the noise of
sample ``n`` comes from ``np.random.default_rng([seed, stream, n // BLOCK])`` (a block
of ``BLOCK`` samples is drawn at once and cached), so the offline simulator stepping
through every sample and the publisher skipping some on a slow tick agree on each one.
``stream`` separates independent uses (0: the engagement; 1: the SITL target waiting
at its start before the engagement clock runs).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sitl_harness.models.target import TargetTrajectory

BLOCK = 1024
_EPS = 1e-9


@dataclass(frozen=True)
class Measurement:
    """One observation of the target, ENU (m, m/s)."""

    n: int  # sample index on the measurement grid
    t_s: float  # engagement time of the sample
    p_enu_m: np.ndarray  # shape (3,)
    v_enu_m_s: np.ndarray  # shape (3,)
    position_cov_diag_m2: np.ndarray  # shape (3,), per ENU axis
    velocity_cov_diag_m2_s2: np.ndarray  # shape (3,)


class MeasurementModel:
    """Measurements of ``trajectory`` as configured by a ``MeasurementSpec``.

    ``spec`` is duck-typed (``rate_hz``, ``position_sigma_m``, ``velocity_sigma_m_s``,
    ``dropouts_s``, ``seed``: ``companion.mission.model.MeasurementSpec``) so that this
    module needs nothing from ``companion``. ``extra_dropouts_s`` adds windows (the
    SITL ``--target-dropout`` faults) on top of the mission's.
    """

    def __init__(self, spec, trajectory: TargetTrajectory,
                 extra_dropouts_s: Sequence[tuple[float, float]] = ()) -> None:
        rate = spec.rate_hz
        if rate is not None and not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"measurement rate_hz must be > 0, got {rate!r}")
        self.trajectory = trajectory
        self.period_s = 1.0 / float(rate) if rate is not None else trajectory.Ts
        self.position_sigma_m = float(spec.position_sigma_m)
        self.velocity_sigma_m_s = float(spec.velocity_sigma_m_s)
        self.dropouts_s = tuple((float(a), float(b)) for a, b in
                                (*spec.dropouts_s, *extra_dropouts_s))
        self.seed = int(spec.seed)
        self._cache: dict[tuple[int, int], np.ndarray] = {}

    # ------------------------------------------------------------------ the grid
    def time_of(self, n: int) -> float:
        return n * self.period_s

    def index_at(self, t_s: float) -> int:
        """Index of the last sample taken at or before ``t_s``."""
        return math.floor(t_s / self.period_s + _EPS)

    def due(self, t_prev_s: float, t_s: float) -> range:
        """Indices of the samples with ``t_prev_s < t_n <= t_s``."""
        return range(self.index_at(t_prev_s) + 1, self.index_at(t_s) + 1)

    def in_dropout(self, t_s: float) -> bool:
        return any(a - _EPS <= t_s <= b + _EPS for a, b in self.dropouts_s)

    # ------------------------------------------------------------------ samples
    def measure(self, n: int) -> Measurement | None:
        """Sample ``n`` of the engagement, or ``None`` inside a dropout."""
        truth = self.truth(n)
        return None if truth is None else self.observe(n, *truth)

    def truth(self, n: int) -> tuple[float, np.ndarray, np.ndarray] | None:
        """``(t_n, p_G(t_n), v_G)`` that sample ``n`` observes (``None`` inside a dropout):
        the noise-free part of :meth:`measure`, which a campaign flying many seeds in
        lockstep adds each seed's draws to."""
        t = self.time_of(n)
        if n < 0 or self.in_dropout(t):
            return None
        return t, self.trajectory.position(t), self.trajectory.v_at(self.held_step(t))

    def held_step(self, t_s: float) -> int:
        """The trajectory step whose held velocity a sample at ``t_s`` measures."""
        return max(math.floor(t_s / self.trajectory.Ts + _EPS), 0)

    def latest(self, t_s: float) -> Measurement | None:
        """The sample taken last at or before ``t_s`` (``None`` in a dropout)."""
        return self.measure(self.index_at(t_s))

    def observe(self, n: int, t_s: float, p_true_enu_m: np.ndarray,
                v_true_enu_m_s: np.ndarray, stream: int = 0) -> Measurement:
        """Noisy observation number ``n`` of a given true state (no dropout check)."""
        w = self.noise(n, stream)
        sp, sv = self.position_sigma_m, self.velocity_sigma_m_s
        p = np.asarray(p_true_enu_m, dtype=float) + sp * w[:3]
        v = np.asarray(v_true_enu_m_s, dtype=float) + sv * w[3:]
        return Measurement(n, float(t_s), p, v, np.full(3, sp * sp), np.full(3, sv * sv))

    def noise(self, n: int, stream: int = 0) -> np.ndarray:
        """The standard-normal draws of sample ``n``, shape (6,): position, velocity."""
        if n < 0 or stream < 0:
            raise ValueError("sample index and stream must be >= 0")
        block, i = divmod(int(n), BLOCK)
        key = (int(stream), block)
        arr = self._cache.get(key)
        if arr is None:
            if len(self._cache) >= 8:
                self._cache.clear()
            arr = noise_block(self.seed, *key)
            self._cache[key] = arr
        return arr[i]


def noise_block(seed: int, stream: int, block: int) -> np.ndarray:
    """Standard-normal draws of samples ``block * BLOCK`` .. ``+ BLOCK - 1`` of ``seed``'s
    ``stream``, shape (BLOCK, 6): what :meth:`MeasurementModel.noise` reads (a campaign
    flying many seeds in lockstep draws the same numbers through it)."""
    return np.random.default_rng([int(seed), int(stream), int(block)]).standard_normal(
        (BLOCK, 6))
