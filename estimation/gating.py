"""The tracker's gate: the innovation gate, the manoeuvre chain and the fading factor.

Shared by :class:`estimation.tracker.TargetTracker` (scalars) and
:class:`estimation.batch_tracker.BatchIMMTracker` (arrays along the run axis): the
rules below are written with ``&``, ``|`` and numpy so that the same function serves
both, with the same floating-point operations in the same order.

* **Gating.** The normalised innovation squared ``NIS = y^T S^-1 y`` (``y = z - H x``,
  ``S = H P H^T + R``, on the combined prior) is compared with
  ``chi2.ppf(gate_prob, dim_z)`` (:func:`gate_thresholds`); a measurement above it is
  rejected. After ``max_consecutive_gated`` rejections in a row the track is taken as
  lost and that measurement re-initialises it.
* **Manoeuvres** (departure from plain gating). A target that manoeuvres harder than
  both models allow produces gated measurements *in a row* that lie along a path, not
  wild points that jump about. After ``manoeuvre_run`` consecutive gated measurements,
  each within reach of the one before (:func:`coherence_reach`: displacement within
  the noise plus twice the estimated speed times the interval), and chained to the
  track (:func:`chained`), the tracker is in a manoeuvre (:func:`manoeuvring`): each
  measurement above the gate is fused with the prior covariance inflated by the
  smallest fading factor ``lambda >= 1`` that brings its NIS down to the gate (the
  fading-memory / strong-tracking idea: trust the model less while it is wrong), as
  long as ``lambda <= FADE_MAX``; a jump that would need more (another object, a
  spoofed source) stays gated and, repeated, re-initialises the track. The state
  ends after :func:`calm_run` measurements in a row inside the gate. ``lambda`` is
  found exactly from the generalised eigenvalues of ``(H P H^T, R)``
  (:func:`fading_factor`): ``NIS(lambda) = sum_i (V^T y)_i^2 / (lambda w_i + 1)``,
  decreasing in ``lambda``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.linalg import eigh
from scipy.stats import chi2

__all__ = [
    "FADE_MAX",
    "calm_run",
    "chained",
    "coherence_reach",
    "coherent_with",
    "fading_factor",
    "gate_thresholds",
    "manoeuvring",
]

FADE_MAX = 1e4  # largest fading factor a manoeuvre may apply to the prior covariance
# a float / int / bool (the scalar tracker), or an array of them along the batch
# tracker's run axis: the rules below serve both
PerRun = Any


def gate_thresholds(gate_prob: float | None) -> dict[int, float]:
    """NIS thresholds ``chi2.ppf(gate_prob, dim_z)`` for ``dim_z`` 3 (position) and 6
    (position and velocity); empty when ``gate_prob`` is None (no gate)."""
    if gate_prob is None:
        return {}
    return {k: float(chi2.ppf(gate_prob, k)) for k in (3, 6)}


def fading_factor(A: np.ndarray, R: np.ndarray, y: np.ndarray, gate: float) -> float:
    """Smallest ``lambda >= 1`` with ``y^T (lambda A + R)^-1 y <= gate`` (``inf`` if none
    up to ``FADE_MAX``).

    With the generalised eigenpairs ``A V = R V diag(w)``, ``V^T R V = I``:
    ``(lambda A + R)^-1 = V diag(1 / (lambda w + 1)) V^T``, so the NIS is the scalar
    ``sum_i c_i^2 / (lambda w_i + 1)`` with ``c = V^T y``, solved by bisection in
    ``log lambda``."""
    try:
        w, V = eigh(A, R)
    except (np.linalg.LinAlgError, ValueError):
        return math.inf
    c2 = (V.T @ y) ** 2
    w = np.maximum(w, 0.0)

    def nis(lam: float) -> float:
        return float(np.sum(c2 / (lam * w + 1.0)))

    if nis(1.0) <= gate:
        return 1.0
    if nis(FADE_MAX) > gate:
        return math.inf
    lo, hi = 0.0, math.log(FADE_MAX)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if nis(math.exp(mid)) > gate:
            lo = mid
        else:
            hi = mid
    return math.exp(hi)


def coherence_reach(tr_R_prev: PerRun, tr_R: PerRun, speed: PerRun, speed_var: PerRun,
                    dt: PerRun) -> PerRun:
    """How far [m] the target may have moved between two measurements ``dt`` [s] apart
    and still be on one path: 3 sigma of the two measurements' noise
    (``tr R_prev + tr R`` [m^2]) plus what twice the ``speed`` [m/s] (plus 3 sigma of
    its estimate, ``speed_var`` = trace of the velocity covariance, and 1 m/s) covers
    in the interval. Floats or arrays along the run axis (numpy broadcasting)."""
    return (3.0 * np.sqrt(tr_R_prev + tr_R)
            + (2.0 * speed + 3.0 * np.sqrt(np.maximum(speed_var, 0.0)) + 1.0) * dt)


def coherent_with(last_z: tuple[float, np.ndarray, float], t_s: float, p: np.ndarray,
                  Rp: np.ndarray, x: np.ndarray, P: np.ndarray,
                  v_meas: np.ndarray | None = None) -> bool:
    """Could the target have moved from the previous measurement ``last_z`` = (t, p,
    tr R_p) to ``p`` (covariance ``Rp``) at ``t_s``, given the prior ``x``, ``P`` and a
    measured velocity ``v_meas``? The scalar tracker's test: ``|p - p_prev|`` within
    :func:`coherence_reach` of the estimated speed (or the measured one if larger: a
    dithering target's mean velocity understates its speed). The batch tracker's
    twin (``BatchIMMTracker._refuse``) computes the speed and its variance along its
    run axis from the mode mixture."""
    t0, p0, trR0 = last_z
    dt = max(t_s - t0, 0.0)
    speed = float(np.linalg.norm(x[3:6]))
    if v_meas is not None:
        speed = max(speed, float(np.linalg.norm(v_meas)))
    allowed = coherence_reach(trR0, float(np.trace(Rp)), speed,
                              float(np.trace(P[3:6, 3:6])), dt)
    return bool(float(np.linalg.norm(p - p0)) <= allowed)


def chained(coherent: PerRun, coherent_run: PerRun, n_gated_run: PerRun) -> PerRun:
    """A gated, coherent measurement continues a manoeuvre chain only if the chain
    starts at the track (an accepted measurement, ``n_gated_run == 0``) or is already
    unbroken (``coherent_run > 0``): a jump away from the track never starts one."""
    return coherent & ((coherent_run > 0) | (n_gated_run == 0))


def manoeuvring(chained_now: PerRun, in_manoeuvre: PerRun, coherent_run: PerRun,
                manoeuvre_run: int) -> PerRun:
    """A measurement above the gate is faded in, not refused: it is chained
    (:func:`chained`) and either ``coherent_run`` (this one counted) reached
    ``manoeuvre_run`` or a manoeuvre is already under way."""
    return chained_now & (in_manoeuvre | (coherent_run >= manoeuvre_run))


def calm_run(manoeuvre_run: int | None) -> int:
    """Measurements in a row inside the gate after which a manoeuvre is over
    (hysteresis)."""
    return manoeuvre_run or 1
