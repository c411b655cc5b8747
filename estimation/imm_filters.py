"""filterpy's Kalman filter and IMM as :class:`estimation.tracker.TargetTracker` drives them.

The prediction and update steps of one filter (``"cv"``, ``"ca"``) or of the IMM over
the CV and CA modes (``"imm"``), with the workarounds filterpy 2.0.0 needs, and the
IMM prediction written out for a look-ahead that leaves the filters alone.
:mod:`estimation.batch_tracker` is a vectorised twin of these steps.

filterpy 2.0.0 notes (why the wrapper does what it does)
--------------------------------------------------------
* ``IMMEstimator.update(None)`` calls ``KalmanFilter.update(None)``, which zeroes ``y``
  but keeps the previous ``S``; the likelihoods ``N(0; 0, S_j)`` then shift the mode
  probabilities toward the filter with the smaller ``S`` although nothing was
  measured. Coasting therefore only predicts.
* ``IMMEstimator.predict`` combines the modes with the posterior ``mu`` instead of the
  predicted ``cbar``, and the mixing weights are computed at the end of ``update`` with
  the ``M`` of that moment. Before each prediction the wrapper sets ``M = M(dt)`` and
  recomputes the mixing weights; after it, ``mu = cbar`` (the predicted mode
  probabilities, needed when predictions follow each other without an update).
* ``IMMEstimator`` passes only ``z`` to ``KalmanFilter.update``, so ``H``, ``R`` and
  ``dim_z`` (used by ``reshape_z``) are set on each filter before an update with
  position (3) or position and velocity (6).
* The mixing weights divide by ``cbar_j``: a mode probability of exactly 0 with no
  inflow (e.g. ``mu = [1, 0]``, ``M = I``) turns both filters' states into NaN at the
  next ``predict``. Mode probabilities are floored at ``MODE_PROB_FLOOR``
  (:func:`estimation.mode_chain.floored`).
* ``KalmanFilter.log_likelihood`` calls ``scipy.stats.multivariate_normal.logpdf``
  (~0.3 ms); :class:`LikelihoodKalmanFilter` computes the same value from ``S``
  directly.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import IMMEstimator, KalmanFilter

from estimation.mode_chain import floored
from estimation.motion_models import CV_ACCEL_HOLD_VAR, I3, Transition, block_diag

__all__ = [
    "FilterSnapshot",
    "LikelihoodKalmanFilter",
    "filters_of",
    "imm_predicted_moments",
    "initial_filter",
    "new_filter",
    "predict_filter",
    "predict_imm",
    "restore",
    "snapshot",
    "update_filters",
]

# each filter's (x, P), and the IMM mode probabilities (None for one filter)
FilterSnapshot = tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray | None]


class LikelihoodKalmanFilter(KalmanFilter):
    """filterpy's KalmanFilter with a cheaper log-likelihood of the last update.

    filterpy 2.0.0 evaluates it with ``scipy.stats.multivariate_normal.logpdf``
    (~0.3 ms a call, an eigendecomposition each time); the value is the same:
    ``log N(y; 0, S) = -(y^T S^-1 y + log det S + dim_z log 2 pi) / 2``.
    """

    _log_likelihood: float | None

    @property
    def log_likelihood(self) -> float:
        if self._log_likelihood is None:
            y = np.ravel(self.y)
            sign, logdet = np.linalg.slogdet(self.S)
            if sign <= 0.0:
                return float(super().log_likelihood)
            maha = float(y @ np.linalg.solve(self.S, y))
            self._log_likelihood = -0.5 * (maha + logdet + len(y) * math.log(2.0 * math.pi))
        return self._log_likelihood


def new_filter(x: np.ndarray, P: np.ndarray) -> LikelihoodKalmanFilter:
    """A filter at state ``x`` (kept 1-D: filterpy keeps 1-D x and z throughout) and
    covariance ``P`` (both copied)."""
    kf = LikelihoodKalmanFilter(dim_x=len(x), dim_z=3)
    kf.x = x.copy()
    kf.P = P.copy()
    return kf


def filters_of(kf: KalmanFilter | IMMEstimator, is_imm: bool) -> list[KalmanFilter]:
    """The Kalman filters of ``kf``: the IMM's modes, or ``kf`` itself."""
    return list(kf.filters) if is_imm else [kf]


def predict_filter(kf: KalmanFilter, F: np.ndarray, Q: np.ndarray) -> None:
    """One filter's prediction with ``F``, ``Q``, the covariance kept symmetric."""
    kf.predict(F=F, Q=Q)
    kf.P = 0.5 * (kf.P + kf.P.T)


def predict_imm(imm: IMMEstimator, M: np.ndarray, FQ: list[Transition]) -> None:
    """The IMM prediction over an interval with mode matrix ``M = M(dt)`` and each
    mode's ``(F, Q)``, as the module notes say (``mu = cbar`` afterwards)."""
    imm.mu = floored(imm.mu)
    imm.M = M
    imm._compute_mixing_probabilities()  # cbar = mu @ M(dt), omega for mixing
    for f, (F, Q) in zip(imm.filters, FQ, strict=True):
        f.F, f.Q = F, Q
    imm.predict()
    imm.mu = imm.cbar.copy()  # predicted mode probabilities
    for f in imm.filters:
        f.P = 0.5 * (f.P + f.P.T)
    imm._compute_state_estimate()
    imm.x_prior, imm.P_prior = imm.x.copy(), imm.P.copy()


def update_filters(kf: KalmanFilter | IMMEstimator, is_imm: bool, z: np.ndarray,
                   H: np.ndarray, R: np.ndarray) -> None:
    """Fuse ``z`` with measurement matrix ``H`` and covariance ``R`` (set on every
    filter first), covariances kept symmetric."""
    for f in filters_of(kf, is_imm):
        f.H, f.R, f.dim_z = H, R, len(z)
    if is_imm:
        kf.cbar = kf.mu.copy()  # prior mode probabilities (mu == cbar after predict)
        kf.update(z)
        for f in kf.filters:
            f.P = 0.5 * (f.P + f.P.T)
        kf._compute_state_estimate()
    else:
        kf.update(z)
        kf.P = 0.5 * (kf.P + kf.P.T)


def imm_predicted_moments(imm: IMMEstimator, M: np.ndarray, FQ: list[Transition],
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Combined (x, P) and mode probabilities ``cbar`` of the IMM predicted over an
    interval (mode matrix ``M``, each mode's ``(F, Q)``), the filters untouched: the
    same prediction as :func:`predict_imm` (Bar-Shalom, Li, Kirubarajan 2001,
    §11.6.6)."""
    mu = floored(imm.mu)
    xs = [np.array(f.x, dtype=float) for f in imm.filters]
    Ps = [np.array(f.P, dtype=float) for f in imm.filters]
    # cbar_j = sum_i mu_i M_ij ; omega_ij = M_ij mu_i / cbar_j
    cbar = mu @ M
    omega = M * mu[:, None] / cbar[None, :]
    x_pred, P_pred = [], []
    for j, (F, Q) in enumerate(FQ):
        x0 = sum(omega[i, j] * xs[i] for i in range(2))
        P0 = sum(omega[i, j] * (Ps[i] + np.outer(xs[i] - x0, xs[i] - x0))
                 for i in range(2))
        x_pred.append(F @ x0)
        P_pred.append(F @ P0 @ F.T + Q)
    x = sum(cbar[j] * x_pred[j] for j in range(2))
    P = sum(cbar[j] * (P_pred[j] + np.outer(x_pred[j] - x, x_pred[j] - x))
            for j in range(2))
    return np.asarray(x), np.asarray(P), cbar


def initial_filter(model: str, x: np.ndarray, Rp: np.ndarray, Pv: np.ndarray, Pa: np.ndarray,
                   mode_prob: np.ndarray, M: np.ndarray) -> KalmanFilter | IMMEstimator:
    """The filter of ``model`` at the 9-state ``x`` with ``P = diag(Rp, Pv, Pa)`` (the
    first 6 states for ``"cv"``; the IMM's CV mode holds the acceleration at 0 with
    variance ``CV_ACCEL_HOLD_VAR``), IMM mode probabilities ``mode_prob`` and Markov
    matrix ``M``."""
    if model == "cv":
        return new_filter(x[:6], block_diag(Rp, Pv))
    if model == "ca":
        return new_filter(x, block_diag(Rp, Pv, Pa))
    cv = new_filter(x, block_diag(Rp, Pv, CV_ACCEL_HOLD_VAR * I3))
    ca = new_filter(x, block_diag(Rp, Pv, Pa))
    return IMMEstimator([cv, ca], mode_prob, M)


def snapshot(kf: KalmanFilter | IMMEstimator, is_imm: bool) -> FilterSnapshot:
    """Each filter's (x, P) and the IMM mode probabilities (None otherwise), copied."""
    fs = [(f.x.copy(), f.P.copy()) for f in filters_of(kf, is_imm)]
    return fs, (kf.mu.copy() if is_imm else None)


def restore(kf: KalmanFilter | IMMEstimator, is_imm: bool, saved: FilterSnapshot) -> None:
    """Put back what :func:`snapshot` took."""
    fs, mu = saved
    for f, (x, P) in zip(filters_of(kf, is_imm), fs, strict=True):
        f.x, f.P = x, P
    if mu is not None:
        kf.mu = mu
        kf._compute_state_estimate()
