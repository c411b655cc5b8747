"""The IMM's mode chain: the Markov matrix over any interval, and the probability floor.

Shared by :class:`estimation.tracker.TargetTracker` and (through it)
:class:`estimation.batch_tracker.BatchIMMTracker`.

Index convention
----------------
``mode_transition[i, j]`` is the probability of being in mode ``j`` at ``t + T``
given mode ``i`` at ``t``, with ``T = mode_transition_dt_s`` (default 1 s): rows are
"from", columns "to", **each row sums to 1**, and mode probabilities propagate as the
row vector ``mode_prob_prior = mode_prob @ mode_transition``. This is how filterpy's
``IMMEstimator`` code uses its ``M`` (``cbar = dot(mu, M)``); its docstring states the
opposite ("M[i, j] is the probability of switching from filter j to filter i").
For an arbitrary interval ``dt`` the chain is taken as continuous-time:
``M(dt) = expm(G dt)`` with the generator ``G = logm(mode_transition) / T``, so ten
steps of 0.1 s equal one of 1 s. A matrix without a valid generator (e.g. one that
swaps the modes) is rejected.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy.linalg import logm

__all__ = [
    "IMM_MODES",
    "MODE_PROB_FLOOR",
    "floored",
    "mode_generator",
    "transition_over",
]

IMM_MODES = ("cv", "ca")  # index of mode_prob / mode_transition rows and columns
MODE_PROB_FLOOR = 1e-12  # keeps every cbar_j > 0 (filterpy divides by it when mixing)


def floored(mode_prob: np.ndarray) -> np.ndarray:
    """Mode probabilities floored at ``MODE_PROB_FLOOR`` and renormalised (filterpy's
    mixing weights divide by ``cbar_j``: an exact 0 with no inflow gives NaN). The
    batch tracker's ``_mix`` does the same in place on its run axis."""
    p = np.maximum(np.asarray(mode_prob, dtype=float), MODE_PROB_FLOOR)
    return p / p.sum()


def mode_generator(M: np.ndarray, T: float) -> np.ndarray:
    """Continuous-time generator G with ``expm(G T) = M``; ValueError if none exists.

    Cached per (M, T): scipy's ``logm`` costs ~50 ms, which every new tracker (every
    run of a campaign) would otherwise pay. Returns a copy (the cache stays intact)."""
    M = np.asarray(M, dtype=float)
    return _mode_generator_cached(M.tobytes(), M.shape, float(T)).copy()


@lru_cache(maxsize=32)
def _mode_generator_cached(data: bytes, shape: tuple[int, ...], T: float) -> np.ndarray:
    M = np.frombuffer(data, dtype=float).reshape(shape)
    if M.ndim != 2 or M.shape[0] != M.shape[1]:
        raise ValueError(f"mode_transition must be square, not {M.shape}")
    if np.any(M < 0.0) or np.any(M > 1.0) or not np.allclose(M.sum(axis=1), 1.0, atol=1e-9):
        raise ValueError("mode_transition must be row-stochastic: mode_transition[i, j] = "
                         "P(mode j at t+T | mode i at t), entries in [0, 1], rows sum to 1")
    if not math.isfinite(T) or T <= 0.0:
        raise ValueError(f"mode_transition_dt_s must be > 0, not {T}")
    with np.errstate(all="ignore"):
        L = logm(M)
    L = np.asarray(L)
    ok = np.all(np.isfinite(L)) and np.max(np.abs(np.imag(L)), initial=0.0) < 1e-9
    G = np.real(L) / T
    off = G - np.diag(np.diag(G))
    if not ok or np.any(off < -1e-9) or not np.allclose(G.sum(axis=1), 0.0, atol=1e-8):
        raise ValueError("mode_transition has no continuous-time generator (logm is not a "
                         "rate matrix), so it cannot be scaled to arbitrary intervals")
    return G


def transition_over(G: np.ndarray, dt_s: float) -> np.ndarray:
    """``M(dt) = expm(G dt)`` of a 2-mode generator: row-stochastic,
    ``[i, j] = P(j at t+dt | i at t)``.

    For ``G = [[-a, a], [b, -b]]`` this is ``Pi + exp(-(a + b) dt) (I - Pi)`` with
    ``Pi`` the stationary distribution ``[b, a] / (a + b)`` in both rows (scipy's
    ``expm`` costs ~2 ms a call)."""
    a, b = G[0, 1], G[1, 0]
    if a + b <= 0.0:
        return np.eye(2)
    Pi = np.array([[b, a], [b, a]]) / (a + b)
    M = Pi + math.exp(-(a + b) * dt_s) * (np.eye(2) - Pi)
    M = np.clip(M, 0.0, 1.0)
    return M / M.sum(axis=1, keepdims=True)
