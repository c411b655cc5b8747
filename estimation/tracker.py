"""Target tracker: filterpy Kalman filters (CV, CA) and an IMM over them.

Parallel navigation copies whatever target velocity it is given (docs/spec/guidance-math.md §8,
§12), so guidance reads a filtered, predicted velocity with covariance from here,
never differenced positions. ENU frame (z up), SI units, time in seconds.

State and models
----------------
The state is ordered ``x = [p (3), v (3), a (3)]`` (ENU position, velocity,
acceleration), the order of :class:`~estimation.target_estimate.TargetEstimate` ``P``.

``model="cv"``  constant velocity, 6 states, white-noise *acceleration* of spectral
    density ``accel_psd`` q_a [m^2/s^3] on each axis (velocity random walk: the
    velocity variance grows by q_a per second)::

        F = [[I, dt I], [0, I]]
        Q = q_a [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]]

``model="ca"``  constant acceleration, 9 states, white-noise *jerk* of spectral
    density ``jerk_psd`` q_j [m^2/s^5]::

        F = [[I, dt I, dt^2/2 I], [0, I, dt I], [0, 0, I]]
        Q = q_j [[dt^5/20, dt^4/8, dt^3/6], [dt^4/8, dt^3/3, dt^2/2],
                 [dt^3/6, dt^2/2, dt]] (x) I

``model="imm"`` (default) an IMM (filterpy ``IMMEstimator``) over mode 0 = CV and
    mode 1 = CA. The CV mode is embedded in the 9-state space so that the two filters
    can be mixed: its acceleration is reset to zero at every prediction
    (``F[a, a] = 0``) and given a tiny variance ``CV_ACCEL_HOLD_VAR``. The CV mode
    covers straight flight with a quiet ``accel_psd``; the CA mode covers turns and
    speed changes (a turning target's centripetal acceleration is slowly varying,
    which the jerk model follows).

F and Q are built for the actual interval ``dt`` at every prediction (irregular
measurement times). Q is filterpy's ``Q_continuous_white_noise(..., block_size=3,
order_by_dim=False)`` (the ``[p, v, a]`` ordering), computed with ``np.kron``.

Mode transition (index convention)
----------------------------------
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

Measurements
------------
:meth:`TargetTracker.update` takes a position and optionally a velocity. ``R_p`` is
the FOLLOW_TARGET ``position_cov`` (per-axis variances, m^2; a 3x3 matrix is also
accepted); without it ``position_sigma_m ** 2`` is used on each axis, and
``velocity_sigma_m_s ** 2`` for a velocity (both floored at ``MIN_SIGMA`` so that a
"perfect" mission, sigma = 0, still gives a regular filter).

* **Gating.** The normalised innovation squared ``NIS = y^T S^-1 y`` (``y = z - H x``,
  ``S = H P H^T + R``, on the combined prior) is compared with
  ``chi2.ppf(gate_prob, dim_z)``; a measurement above it is rejected, counted in
  ``counters["gated"]`` and reported by the returned :class:`UpdateOutcome`. After
  ``max_consecutive_gated`` rejections in a row the track is taken as lost and that
  measurement re-initialises it (``"reinitialised"``).
* **Manoeuvres** (departure from plain gating). A target that manoeuvres harder than
  both models allow produces gated measurements *in a row* that lie along a path, not
  wild points that jump about. After ``manoeuvre_run`` consecutive gated measurements,
  each within reach of the one before (``_coherent``: displacement within the noise plus
  twice the estimated speed times the interval), the tracker is in a manoeuvre: each
  measurement above the gate is fused with the prior covariance inflated by the
  smallest fading factor ``lambda >= 1`` that brings its NIS down to the gate (the
  fading-memory / strong-tracking idea: trust the model less while it is wrong), as
  long as ``lambda <= FADE_MAX``; a jump that would need more (another object, a
  spoofed source) stays gated and, repeated, re-initialises the track. The state
  ends at the first measurement inside the gate. Counted in ``counters["faded"]``
  and reported as ``"faded"`` (accepted). ``lambda`` is found exactly from the
  generalised eigenvalues of ``(H P H^T, R)``:
  ``NIS(lambda) = sum_i (V^T y)_i^2 / (lambda w_i + 1)``, decreasing in ``lambda``.
* **Invalid data.** A NaN/inf time, position, velocity or covariance, a wrong shape or
  a non-positive-definite covariance never reaches the state: counted as
  ``invalid``. A measurement older than the filter's time is counted as
  ``out_of_order`` and dropped (no retrodiction): look ahead with
  ``estimate(t_s)``, which does not move the filter, rather than ``predict_to``.
* **Dropouts.** No measurement means predict only (:meth:`predict_to`; filterpy's
  ``update(None)`` is never called, see below). If more than ``reinit_gap_s`` (default
  10 s; ``None`` disables) passed since the last accepted measurement, the next valid
  one re-initialises the track instead of being fused: after such a gap the
  prediction says little and an old velocity mostly misleads.
* **Initialisation** from the first valid measurement: ``x = [z_p, z_v or 0, 0]`` and
  ``P = diag(R_p, R_v or init_velocity_sigma_m_s^2 I, init_accel_sigma_m_s2^2 I)``.
  With a diffuse velocity prior, the second update gives (in the limit) the two-point
  start ``v = (z_2 - z_1)/dt``, so no separate two-point path exists.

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
  next ``predict``. Mode probabilities are floored at ``MODE_PROB_FLOOR``.
* ``KalmanFilter.log_likelihood`` calls ``scipy.stats.multivariate_normal.logpdf``
  (~0.3 ms); :class:`_KalmanFilter` computes the same value from ``S`` directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from filterpy.kalman import IMMEstimator, KalmanFilter
from scipy.linalg import eigh, logm
from scipy.stats import chi2

from estimation.target_estimate import TargetEstimate

MODELS = ("cv", "ca", "imm")
IMM_MODES = ("cv", "ca")  # index of mode_prob / mode_transition rows and columns
ACCEL_PSD_DEFAULT = {"cv": 1.0, "ca": 1.0, "imm": 0.05}  # [m^2/s^3]; unused by "ca"
MIN_SIGMA = 0.05  # [m], [m/s]: floor of the default measurement sigmas (RTK-grade)
FADE_MAX = 1e4  # largest fading factor a manoeuvre may apply to the prior covariance
CV_ACCEL_HOLD_VAR = 1e-8  # [(m/s^2)^2]: variance of the held-at-zero CV acceleration
MODE_PROB_FLOOR = 1e-12  # keeps every cbar_j > 0 (filterpy divides by it when mixing)
_I3 = np.eye(3)
_DT_CACHE_MAX = 16  # distinct intervals remembered per tracker (F, Q and M(dt))


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _H(dim_z: int, dim_x: int) -> np.ndarray:
    """Measurement matrix of position (dim_z 3) or position and velocity (6)."""
    H = np.zeros((dim_z, dim_x))
    H[:, 0:dim_z] = np.eye(dim_z)
    return _read_only(H)


_HS = {(dz, dx): _H(dz, dx) for dz in (3, 6) for dx in (6, 9)}


def _block_diag(*blocks: np.ndarray) -> np.ndarray:
    """``scipy.linalg.block_diag`` of square float blocks, the same values without its
    per-call overhead (~0.25 ms, a sizeable share of one update)."""
    n = sum(b.shape[0] for b in blocks)
    out = np.zeros((n, n))
    i = 0
    for b in blocks:
        k = b.shape[0]
        out[i:i + k, i:i + k] = b
        i += k
    return out
# Variances of a uniformly distributed angle: what "nothing known" means for the
# flight-path angle mu in [-pi/2, pi/2] and the heading varpi in (-pi, pi].
MU_VAR_CAP = math.pi**2 / 12.0
VARPI_VAR_CAP = math.pi**2 / 3.0


@dataclass(frozen=True)
class UpdateOutcome:
    """What :meth:`TargetTracker.update` did with one measurement.

    ``status`` is one of ``"initialised"``, ``"accepted"``, ``"faded"`` (a manoeuvre:
    fused with an inflated prior), ``"reinitialised"`` (``accepted`` is True for these
    four), ``"gated"``, ``"invalid"``,
    ``"out_of_order"``. ``nis`` is the normalised innovation squared against the
    threshold ``gate`` (both None when no innovation was formed).
    """

    accepted: bool
    status: str
    nis: float | None = None
    gate: float | None = None
    reason: str = ""


def F_cv(dt: float, dim_x: int = 6) -> np.ndarray:
    """CV transition over ``dt``; with ``dim_x=9`` the acceleration is reset to zero."""
    F = np.eye(dim_x)
    F[0:3, 3:6] = dt * _I3
    if dim_x == 9:
        F[6:9, 6:9] = 0.0
    return F


def F_ca(dt: float) -> np.ndarray:
    """CA transition over ``dt`` (9 states)."""
    F = np.eye(9)
    F[0:3, 3:6] = dt * _I3
    F[3:6, 6:9] = dt * _I3
    F[0:3, 6:9] = 0.5 * dt * dt * _I3
    return F


def Q_cv(dt: float, accel_psd: float, dim_x: int = 6) -> np.ndarray:
    """White-noise-acceleration Q over ``dt`` (``accel_psd`` in m^2/s^3).

    Equal to filterpy's ``Q_continuous_white_noise(2, dt, accel_psd, block_size=3,
    order_by_dim=False)`` (tested), written with ``np.kron``: filterpy's reordering
    loop costs ~50 us a call, a sizeable share of one update."""
    # Q = q_a [[dt^3/3, dt^2/2], [dt^2/2, dt]] (x) I_3
    Q1 = np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]]) * accel_psd
    if dim_x == 9:
        Q9 = np.zeros((9, 9))
        Q9[0:6, 0:6] = np.kron(Q1, _I3)
        Q9[6:9, 6:9] = CV_ACCEL_HOLD_VAR * _I3
        return Q9
    return np.kron(Q1, _I3)


def Q_ca(dt: float, jerk_psd: float) -> np.ndarray:
    """White-noise-jerk Q over ``dt`` (``jerk_psd`` in m^2/s^5); equal to filterpy's
    ``Q_continuous_white_noise(3, dt, jerk_psd, block_size=3, order_by_dim=False)``."""
    # Q = q_j [[dt^5/20, dt^4/8, dt^3/6], [dt^4/8, dt^3/3, dt^2/2], [dt^3/6, dt^2/2, dt]] (x) I
    Q1 = np.array([[dt**5 / 20.0, dt**4 / 8.0, dt**3 / 6.0],
                   [dt**4 / 8.0, dt**3 / 3.0, dt**2 / 2.0],
                   [dt**3 / 6.0, dt**2 / 2.0, dt]]) * jerk_psd
    return np.kron(Q1, _I3)


def _as_cov3(R: object, what: str) -> np.ndarray:
    """Per-axis variances (3,) or a 3x3 matrix -> a symmetric positive-definite 3x3."""
    R = np.asarray(R, dtype=float)
    diagonal = R.shape == (3,)
    if diagonal:
        R = np.diag(R)
    if R.shape != (3, 3):
        raise _Invalid(f"{what} must have shape (3,) or (3, 3), not {R.shape}")
    if not np.all(np.isfinite(R)):
        raise _Invalid(f"non-finite {what}")
    R = 0.5 * (R + R.T)
    # a diagonal matrix's eigenvalues are its diagonal (no eigensolver needed)
    smallest = float(np.min(np.diag(R))) if diagonal else np.linalg.eigvalsh(R)[0]
    if smallest <= 0.0:
        raise _Invalid(f"{what} is not positive definite")
    return R


def _as_vec3(v: object, what: str) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.shape != (3,):
        raise _Invalid(f"{what} must have shape (3,), not {v.shape}")
    if not np.all(np.isfinite(v)):
        raise _Invalid(f"non-finite {what}")
    return v


def _fading_factor(A: np.ndarray, R: np.ndarray, y: np.ndarray, gate: float) -> float:
    """Smallest ``lambda >= 1`` with ``y^T (lambda A + R)^-1 y <= gate`` (``inf`` if none).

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


def _floored(mode_prob: np.ndarray) -> np.ndarray:
    p = np.maximum(np.asarray(mode_prob, dtype=float), MODE_PROB_FLOOR)
    return p / p.sum()


class _Invalid(ValueError):
    """A measurement that must not reach the state (never escapes the tracker)."""


class _KalmanFilter(KalmanFilter):
    """filterpy's KalmanFilter with a cheaper log-likelihood of the last update.

    filterpy 2.0.0 evaluates it with ``scipy.stats.multivariate_normal.logpdf``
    (~0.3 ms a call, an eigendecomposition each time); the value is the same:
    ``log N(y; 0, S) = -(y^T S^-1 y + log det S + dim_z log 2 pi) / 2``.
    """

    @property
    def log_likelihood(self) -> float:
        if self._log_likelihood is None:
            y = np.ravel(self.y)
            sign, logdet = np.linalg.slogdet(self.S)
            if sign <= 0.0:
                return super().log_likelihood
            maha = float(y @ np.linalg.solve(self.S, y))
            self._log_likelihood = -0.5 * (maha + logdet + len(y) * math.log(2.0 * math.pi))
        return self._log_likelihood


def _mode_generator(M: np.ndarray, T: float) -> np.ndarray:
    """Continuous-time generator G with ``expm(G T) = M``; ValueError if none exists.

    Cached per (M, T): scipy's ``logm`` costs ~50 ms, which every new tracker (every
    run of a campaign) would otherwise pay."""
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


class TargetTracker:
    """Kalman / IMM tracker of the target's position, velocity and acceleration.

    Parameters
    ----------
    model : ``"cv"``, ``"ca"`` or ``"imm"`` (default).
    accel_psd : spectral density q_a of the CV model's white acceleration [m^2/s^3];
        default ``ACCEL_PSD_DEFAULT[model]``: 1.0 for ``"cv"`` alone (it must also
        absorb turns), 0.05 for the IMM's quiet CV mode (the CA mode takes the turns).
    jerk_psd : spectral density q_j of the CA model's white jerk [m^2/s^5].
    position_sigma_m, velocity_sigma_m_s : default measurement sigmas (the mission's
        ``position_sigma`` / ``velocity_sigma``), used when ``update`` gets no R.
    gate_prob : chi-square gate probability (NIS threshold ``chi2.ppf(gate_prob,
        dim_z)``); ``None`` disables gating.
    max_consecutive_gated : this many gated measurements in a row re-initialise.
    manoeuvre_run : this many gated measurements in a row start a manoeuvre (fused
        with a fading factor, see the module notes); ``None`` never fades.
    reinit_gap_s : after a gap longer than this since the last accepted measurement the
        next one re-initialises the track (``None``: never).
    init_velocity_sigma_m_s, init_accel_sigma_m_s2 : prior sigmas at initialisation
        when no velocity is measured, and of the acceleration.
    mode_prob : initial IMM mode probabilities over ``IMM_MODES`` (CV, CA).
    mode_transition : IMM Markov matrix over ``mode_transition_dt_s`` seconds,
        ``mode_transition[i, j] = P(mode j at t+T | mode i at t)`` (rows sum to 1);
        default ``[[0.9, 0.1], [0.1, 0.9]]`` per ``mode_transition_dt_s`` = 1 s.

    Attributes
    ----------
    counters : dict with ``updates`` (accepted, including (re)initialisations),
        ``gated``, ``invalid``, ``out_of_order``, ``reinits``, ``predictions``
        (predictions that advanced the filter's time).
    kf : the filterpy ``KalmanFilter`` (``"cv"``, ``"ca"``) or ``IMMEstimator``
        (``"imm"``), None before initialisation. Its ``x`` (dim_x,) and ``P``
        (dim_x, dim_x) use the ``[p, v, a]`` order.
    """

    def __init__(
        self,
        model: str = "imm",
        *,
        accel_psd: float | None = None,
        jerk_psd: float = 2.0,
        position_sigma_m: float = 1.0,
        velocity_sigma_m_s: float = 0.5,
        gate_prob: float | None = 0.9997,
        max_consecutive_gated: int = 10,
        manoeuvre_run: int | None = 3,
        reinit_gap_s: float | None = 10.0,
        init_velocity_sigma_m_s: float = 20.0,
        init_accel_sigma_m_s2: float = 3.0,
        mode_prob: tuple[float, ...] | np.ndarray = (0.8, 0.2),
        mode_transition: np.ndarray | None = None,
        mode_transition_dt_s: float = 1.0,
    ) -> None:
        if model not in MODELS:
            raise ValueError(f"model must be one of {MODELS}, not {model!r}")
        if accel_psd is None:
            accel_psd = ACCEL_PSD_DEFAULT[model]
        for name, value in (("accel_psd", accel_psd), ("jerk_psd", jerk_psd),
                            ("init_velocity_sigma_m_s", init_velocity_sigma_m_s),
                            ("init_accel_sigma_m_s2", init_accel_sigma_m_s2)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, not {value}")
        for name, value in (("position_sigma_m", position_sigma_m),
                            ("velocity_sigma_m_s", velocity_sigma_m_s)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, not {value}")
        if gate_prob is not None and not 0.0 < gate_prob < 1.0:
            raise ValueError(f"gate_prob must be in (0, 1) or None, not {gate_prob}")
        if max_consecutive_gated < 1:
            raise ValueError("max_consecutive_gated must be >= 1")
        if reinit_gap_s is not None and not reinit_gap_s > 0.0:
            raise ValueError(f"reinit_gap_s must be > 0 or None, not {reinit_gap_s}")
        self.model = model
        self.dim_x = 6 if model == "cv" else 9
        self.accel_psd = float(accel_psd)
        self.jerk_psd = float(jerk_psd)
        self.position_sigma_m = float(position_sigma_m)
        self.velocity_sigma_m_s = float(velocity_sigma_m_s)
        self._R_p_default = max(self.position_sigma_m, MIN_SIGMA) ** 2 * _I3
        self._R_v_default = max(self.velocity_sigma_m_s, MIN_SIGMA) ** 2 * _I3
        self.gate_prob = gate_prob
        self.max_consecutive_gated = int(max_consecutive_gated)
        if manoeuvre_run is not None and manoeuvre_run < 1:
            raise ValueError("manoeuvre_run must be >= 1 or None")
        self.manoeuvre_run = manoeuvre_run
        self.reinit_gap_s = reinit_gap_s
        self.init_velocity_sigma_m_s = float(init_velocity_sigma_m_s)
        self.init_accel_sigma_m_s2 = float(init_accel_sigma_m_s2)
        self._gates = {} if gate_prob is None else {
            k: float(chi2.ppf(gate_prob, k)) for k in (3, 6)}

        p0 = np.asarray(mode_prob, dtype=float)
        if p0.shape != (2,) or np.any(p0 < 0.0) or not np.all(np.isfinite(p0)) \
                or p0.sum() <= 0.0:
            raise ValueError("mode_prob must be two non-negative probabilities (CV, CA)")
        self._mode_prob0 = _floored(p0)
        M = (np.array([[0.9, 0.1], [0.1, 0.9]]) if mode_transition is None
             else np.array(mode_transition, dtype=float))
        if M.shape != (2, 2):
            raise ValueError(f"mode_transition must be 2x2 (CV, CA), not {M.shape}")
        self.mode_transition = M
        self.mode_transition_dt_s = float(mode_transition_dt_s)
        self._G = _mode_generator(M, self.mode_transition_dt_s)

        self.kf: KalmanFilter | IMMEstimator | None = None
        # per interval dt: a regular rate gives a few distinct floats (t - t_prev rounds)
        self._fq_cache: dict[float, list[tuple[np.ndarray, np.ndarray]]] = {}
        self._M_cache: dict[float, np.ndarray] = {}
        self._t: float | None = None
        self._t_last_update: float | None = None
        self._n_gated_run = 0
        self._coherent_run = 0  # gated measurements in a row, each coherent with the last
        self._in_manoeuvre = False
        self._quiet_run = 0  # measurements inside the gate in a row (manoeuvre hysteresis)
        self._last_z: tuple[float, np.ndarray, float] | None = None  # (t, p, tr R_p)
        self.counters = {"updates": 0, "gated": 0, "faded": 0, "invalid": 0, "out_of_order": 0,
                         "reinits": 0, "predictions": 0}

    @classmethod
    def from_measurement_spec(cls, spec: object, **kwargs: object) -> TargetTracker:
        """Defaults from a mission ``MeasurementSpec`` (duck-typed: ``position_sigma_m``,
        ``velocity_sigma_m_s``); other keywords go to the constructor."""
        kwargs.setdefault("position_sigma_m", float(spec.position_sigma_m))
        kwargs.setdefault("velocity_sigma_m_s", float(spec.velocity_sigma_m_s))
        return cls(**kwargs)

    # ------------------------------------------------------------------ state access

    @property
    def is_initialised(self) -> bool:
        return self.kf is not None

    @property
    def t_s(self) -> float | None:
        """Time [s] of the filter's state (last prediction or update)."""
        return self._t

    @property
    def mode_prob(self) -> np.ndarray | None:
        """IMM mode probabilities over ``IMM_MODES`` = (CV, CA); None for cv / ca."""
        if self.model != "imm":
            return None
        if self.kf is None:
            return self._mode_prob0.copy()
        return np.array(self.kf.mu, dtype=float)

    def mode_transition_for(self, dt_s: float) -> np.ndarray:
        """``M(dt) = expm(G dt)``: row-stochastic, ``[i, j] = P(j at t+dt | i at t)``.

        For the 2-mode generator ``G = [[-a, a], [b, -b]]`` this is
        ``Pi + exp(-(a + b) dt) (I - Pi)`` with ``Pi`` the stationary distribution
        ``[b, a] / (a + b)`` in both rows (scipy's ``expm`` costs ~2 ms a call)."""
        dt_s = float(dt_s)
        cached = self._M_cache.get(dt_s)
        if cached is not None:  # a regular measurement rate repeats dt
            return cached.copy()
        a, b = self._G[0, 1], self._G[1, 0]
        if a + b <= 0.0:
            M = np.eye(2)
        else:
            Pi = np.array([[b, a], [b, a]]) / (a + b)
            M = Pi + math.exp(-(a + b) * dt_s) * (np.eye(2) - Pi)
            M = np.clip(M, 0.0, 1.0)
            M = M / M.sum(axis=1, keepdims=True)
        if len(self._M_cache) >= _DT_CACHE_MAX:
            self._M_cache.clear()
        self._M_cache[dt_s] = M
        return M.copy()

    def _filters(self) -> list[KalmanFilter]:
        return list(self.kf.filters) if self.model == "imm" else [self.kf]

    def _FQ(self, dt: float) -> list[tuple[np.ndarray, np.ndarray]]:
        """(F, Q) of each filter over ``dt``, in the order of ``_filters()``; reused
        when ``dt`` repeats exactly (a regular measurement rate: a handful of floats)."""
        cached = self._fq_cache.get(dt)
        if cached is not None:
            return cached
        if self.model == "cv":
            FQ = [(F_cv(dt), Q_cv(dt, self.accel_psd))]
        elif self.model == "ca":
            FQ = [(F_ca(dt), Q_ca(dt, self.jerk_psd))]
        else:
            FQ = [(F_cv(dt, 9), Q_cv(dt, self.accel_psd, 9)), (F_ca(dt), Q_ca(dt, self.jerk_psd))]
        if len(self._fq_cache) >= _DT_CACHE_MAX:
            self._fq_cache.clear()
        self._fq_cache[dt] = FQ
        return FQ

    def _xP(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.kf.x, dtype=float), np.array(self.kf.P, dtype=float)

    # ------------------------------------------------------------------- prediction

    def predict_to(self, t_s: float) -> None:
        """Advance the filter to ``t_s`` (predict only: a dropout, or a step without a
        measurement). ``t_s`` earlier than the filter's time is a caller error."""
        self._require_init()
        t_s = float(t_s)
        if not math.isfinite(t_s):
            raise ValueError(f"t_s must be finite, not {t_s}")
        dt = t_s - self._t
        if dt < 0.0:
            raise ValueError(f"cannot predict backwards: t_s={t_s} < filter time {self._t}")
        if dt == 0.0:
            return
        FQ = self._FQ(dt)
        if self.model == "imm":
            imm = self.kf
            imm.mu = _floored(imm.mu)
            imm.M = self.mode_transition_for(dt)
            imm._compute_mixing_probabilities()  # cbar = mu @ M(dt), omega for mixing
            for f, (F, Q) in zip(imm.filters, FQ, strict=True):
                f.F, f.Q = F, Q
            imm.predict()
            imm.mu = imm.cbar.copy()  # predicted mode probabilities
            for f in imm.filters:
                f.P = 0.5 * (f.P + f.P.T)
            imm._compute_state_estimate()
            imm.x_prior, imm.P_prior = imm.x.copy(), imm.P.copy()
        else:
            F, Q = FQ[0]
            self.kf.predict(F=F, Q=Q)
            self.kf.P = 0.5 * (self.kf.P + self.kf.P.T)
        self._t = t_s
        self.counters["predictions"] += 1

    def _predicted(self, t_s: float | None) -> tuple[float, np.ndarray, np.ndarray,
                                                      np.ndarray | None]:
        """(t, x, P, mode_prob) at ``t_s`` without touching the filter."""
        self._require_init()
        if t_s is None or float(t_s) == self._t:
            x, P = self._xP()
            return self._t, x, P, self.mode_prob
        t_s = float(t_s)
        dt = t_s - self._t
        if not math.isfinite(t_s) or dt < 0.0:
            raise ValueError(f"cannot predict to t_s={t_s} from filter time {self._t}")
        FQ = self._FQ(dt)
        if self.model != "imm":
            F, Q = FQ[0]
            x, P = self._xP()
            return t_s, F @ x, F @ P @ F.T + Q, None
        # IMM prediction (Bar-Shalom, Li, Kirubarajan 2001, §11.6.6), same as predict_to
        M = self.mode_transition_for(dt)
        mu = _floored(self.kf.mu)
        xs = [np.array(f.x, dtype=float) for f in self.kf.filters]
        Ps = [np.array(f.P, dtype=float) for f in self.kf.filters]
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
        return t_s, x, P, cbar

    # ---------------------------------------------------------------------- update

    def update(self, t_s: float, p_enu: np.ndarray, v_enu: np.ndarray | None = None,
               R_p: np.ndarray | None = None, R_v: np.ndarray | None = None,
               ) -> UpdateOutcome:
        """Fuse one measurement taken at ``t_s`` [s]: ENU position ``p_enu`` [m], optional
        ENU velocity ``v_enu`` [m/s], with per-axis variances (or 3x3 covariances)
        ``R_p`` [m^2] (FOLLOW_TARGET ``position_cov``) and ``R_v`` [m^2/s^2]; missing
        ones come from ``position_sigma_m`` / ``velocity_sigma_m_s``. Never raises on
        bad data: the outcome says what happened (and ``counters`` count it)."""
        try:
            t_s = float(t_s)
            if not math.isfinite(t_s):
                raise _Invalid(f"non-finite time {t_s}")
            p = _as_vec3(p_enu, "position")
            v = None if v_enu is None else _as_vec3(v_enu, "velocity")
            Rp = self._R_p_default if R_p is None else _as_cov3(R_p, "R_p")
            Rv = None
            if v is not None:
                Rv = self._R_v_default if R_v is None else _as_cov3(R_v, "R_v")
        except (_Invalid, TypeError, ValueError) as exc:
            self.counters["invalid"] += 1
            return UpdateOutcome(False, "invalid", reason=str(exc))

        if self.kf is None:
            self._initialise(t_s, p, v, Rp, Rv)
            return UpdateOutcome(True, "initialised")
        if t_s < self._t:
            self.counters["out_of_order"] += 1
            return UpdateOutcome(False, "out_of_order",
                                 reason=f"t_s={t_s} < filter time {self._t}")
        if self.reinit_gap_s is not None and t_s - self._t_last_update > self.reinit_gap_s:
            self._initialise(t_s, p, v, Rp, Rv)
            self.counters["reinits"] += 1
            return UpdateOutcome(True, "reinitialised",
                                 reason=f"gap {t_s - self._t_last_update:.3g} s")

        saved = self._snapshot()
        self.predict_to(t_s)
        if v is None:
            z, R = p, Rp
        else:
            z, R = np.concatenate([p, v]), _block_diag(Rp, Rv)
        H = _HS[len(z), self.dim_x]
        x, P = self._xP()
        # y = z - H x ; S = H P H' + R ; NIS = y' S^-1 y  (on the combined prior)
        y = z - H @ x
        S = H @ P @ H.T + R
        nis = float(y @ np.linalg.solve(S, y))
        gate = self._gates.get(len(z))
        fade = 1.0
        coherent = self._coherent(t_s, p, Rp, x, P, v)
        self._last_z = (t_s, p, float(np.trace(Rp)))
        if gate is not None and not nis <= gate:
            # the chain must start at the track (an accepted measurement) and stay
            # unbroken: a jump away from the track never starts a manoeuvre
            chained = coherent and (self._coherent_run > 0 or self._n_gated_run == 0)
            self._coherent_run = self._coherent_run + 1 if chained else 0
            coherent = chained
        if gate is not None and not nis <= gate and self._manoeuvring(coherent):
            fade = _fading_factor(H @ P @ H.T, R, y, gate)
        if gate is not None and not nis <= gate and fade > FADE_MAX:
            fade = 1.0
            self._in_manoeuvre = False
        elif fade > 1.0:
            self._in_manoeuvre = True
            for f in self._filters():
                f.P = fade * f.P
            if self.model == "imm":
                self.kf._compute_state_estimate()
        if gate is not None and not nis <= gate and fade == 1.0:
            self._n_gated_run += 1
            if self._n_gated_run >= self.max_consecutive_gated:
                self._initialise(t_s, p, v, Rp, Rv)
                self.counters["reinits"] += 1
                return UpdateOutcome(True, "reinitialised", nis, gate,
                                     f"{self._n_gated_run} consecutive gated measurements")
            self.counters["gated"] += 1
            return UpdateOutcome(False, "gated", nis, gate)

        for f in self._filters():
            f.H, f.R, f.dim_z = H, R, len(z)
        if self.model == "imm":
            imm = self.kf
            imm.cbar = imm.mu.copy()  # prior mode probabilities (mu == cbar after predict)
            imm.update(z)
            for f in imm.filters:
                f.P = 0.5 * (f.P + f.P.T)
            imm._compute_state_estimate()
        else:
            self.kf.update(z)
            self.kf.P = 0.5 * (self.kf.P + self.kf.P.T)
        x, P = self._xP()
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))
                and (self.model != "imm" or np.all(np.isfinite(self.kf.mu)))):
            self._restore(saved)  # defensive: never keep a non-finite state
            self.counters["invalid"] += 1
            return UpdateOutcome(False, "invalid", nis, gate, "non-finite posterior")
        self._n_gated_run = 0
        self._t_last_update = t_s
        self.counters["updates"] += 1
        if fade > 1.0:
            self._quiet_run = 0
            self.counters["faded"] += 1
            return UpdateOutcome(True, "faded", nis, gate, f"fading factor {fade:.3g}")
        self._coherent_run = 0
        self._quiet_run += 1
        if self._quiet_run >= (self.manoeuvre_run or 1):  # hysteresis: calm again
            self._in_manoeuvre = False
        return UpdateOutcome(True, "accepted", nis, gate)

    def _manoeuvring(self, coherent: bool) -> bool:
        """True when a measurement above the gate is to be faded in, not refused: it
        continues a run of ``manoeuvre_run`` gated measurements each coherent with the
        one before (:meth:`_coherent`), or a manoeuvre already under way."""
        if self.manoeuvre_run is None or not coherent:
            return False
        return self._in_manoeuvre or self._coherent_run >= self.manoeuvre_run

    def _coherent(self, t_s: float, p: np.ndarray, Rp: np.ndarray, x: np.ndarray,
                  P: np.ndarray, v_meas: np.ndarray | None = None) -> bool:
        """Could the target have moved from the previous measurement to ``p``?

        A manoeuvre moves the measurements along a path; wild points jump about. The
        displacement ``|p - p_prev|`` must be within the two measurements' noise
        (3 sigma of ``tr R_prev + tr R``) plus what twice the speed (the estimated one,
        or the measured one if larger, plus 3 sigma of the estimate and 1 m/s) covers in
        the interval."""
        if self._last_z is None:
            return False
        t0, p0, trR0 = self._last_z
        dt = max(t_s - t0, 0.0)
        speed = float(np.linalg.norm(x[3:6]))
        if v_meas is not None:  # a dithering target's mean velocity understates its speed
            speed = max(speed, float(np.linalg.norm(v_meas)))
        speed_sigma = math.sqrt(max(float(np.trace(P[3:6, 3:6])), 0.0))
        allowed = (3.0 * math.sqrt(trR0 + float(np.trace(Rp)))
                   + (2.0 * speed + 3.0 * speed_sigma + 1.0) * dt)
        return float(np.linalg.norm(p - p0)) <= allowed

    def _initialise(self, t_s: float, p: np.ndarray, v: np.ndarray | None,
                    Rp: np.ndarray, Rv: np.ndarray | None) -> None:
        x = np.zeros(9)
        x[0:3] = p
        Pv = (self.init_velocity_sigma_m_s**2 * _I3) if v is None else Rv
        if v is not None:
            x[3:6] = v
        Pa = self.init_accel_sigma_m_s2**2 * _I3
        if self.model == "cv":
            self.kf = self._kf(x[:6], _block_diag(Rp, Pv))
        elif self.model == "ca":
            self.kf = self._kf(x, _block_diag(Rp, Pv, Pa))
        else:
            cv = self._kf(x, _block_diag(Rp, Pv, CV_ACCEL_HOLD_VAR * _I3))
            ca = self._kf(x, _block_diag(Rp, Pv, Pa))
            self.kf = IMMEstimator([cv, ca], self._mode_prob0.copy(),
                                   self.mode_transition_for(0.0))
        self._t = t_s
        self._t_last_update = t_s
        self._n_gated_run = 0
        self._coherent_run = 0
        self._in_manoeuvre = False
        self._last_z = (t_s, p, float(np.trace(Rp)))
        self.counters["updates"] += 1

    @staticmethod
    def _kf(x: np.ndarray, P: np.ndarray) -> KalmanFilter:
        kf = _KalmanFilter(dim_x=len(x), dim_z=3)
        kf.x = x.copy()  # 1-D state: filterpy keeps 1-D x and z throughout
        kf.P = P.copy()
        return kf

    def _snapshot(self) -> tuple:
        fs = [(f.x.copy(), f.P.copy()) for f in self._filters()]
        mu = None if self.model != "imm" else self.kf.mu.copy()
        return self._t, fs, mu

    def _restore(self, snap: tuple) -> None:
        t, fs, mu = snap
        for f, (x, P) in zip(self._filters(), fs, strict=True):
            f.x, f.P = x, P
        if mu is not None:
            self.kf.mu = mu
            self.kf._compute_state_estimate()
        self._t = t

    def _require_init(self) -> None:
        if self.kf is None:
            raise RuntimeError("tracker not initialised: no valid measurement yet")

    # --------------------------------------------------------------------- outputs

    def estimate(self, t_s: float | None = None) -> TargetEstimate:
        """The estimate at the filter's time, or predicted to ``t_s`` (>= filter time)
        without changing the filter. ``P`` is 9x9 over [p, v, a]; for ``"cv"`` the
        acceleration is zero by assumption and its covariance block is zero."""
        t, x, P, _ = self._predicted(t_s)
        if self.model == "cv":
            P9 = np.zeros((9, 9))
            P9[0:6, 0:6] = P
            return TargetEstimate(t, x[0:3], x[3:6], np.zeros(3), P9)
        return TargetEstimate(t, x[0:3], x[3:6], x[6:9], P)

    def predicted_mode_prob(self, t_s: float) -> np.ndarray | None:
        """IMM mode probabilities predicted to ``t_s`` (no update), None for cv / ca."""
        return self._predicted(t_s)[3]

    def flight_angles(self, t_s: float | None = None) -> tuple[float, float, np.ndarray]:
        """Flight-path angle ``mu`` and heading ``varpi`` [rad] of the estimated velocity
        (docs/spec/guidance-math.md §1: ``v = |v| d(mu, varpi)``) and their 2x2 covariance
        ``C_angles`` by first-order propagation of the 3x3 velocity covariance::

            h = hypot(v_x, v_y), s^2 = |v|^2
            d mu / d v    = [-v_x v_z / (s^2 h), -v_y v_z / (s^2 h), h / s^2]
            d varpi / d v = [-v_y / h^2, v_x / h^2, 0]
            C_angles = J P_vv J^T

        Where the linearisation breaks down (|v| or h near 0 against its uncertainty)
        each variance is capped at that of a uniform angle (``MU_VAR_CAP`` = pi^2/12,
        ``VARPI_VAR_CAP`` = pi^2/3), keeping the correlation; never NaN."""
        est = self.estimate(t_s)
        v = est.v_m_s
        Pvv = est.P[3:6, 3:6]
        vx, vy, vz = (float(c) for c in v)
        h = math.hypot(vx, vy)
        s2 = h * h + vz * vz
        mu = math.atan2(vz, h)
        varpi = math.atan2(vy, vx)
        h_safe = max(h, 1e-12)
        s2_safe = max(s2, 1e-24)
        J = np.array([[-vx * vz / (s2_safe * h_safe), -vy * vz / (s2_safe * h_safe),
                       h / s2_safe],
                      [-vy / h_safe**2, vx / h_safe**2, 0.0]])
        with np.errstate(all="ignore"):
            C = J @ Pvv @ J.T
        caps = (MU_VAR_CAP, VARPI_VAR_CAP)
        var = [C[k, k] if math.isfinite(C[k, k]) and C[k, k] <= caps[k] else caps[k]
               for k in range(2)]
        if h == 0.0:
            var[1] = caps[1]
        if s2 == 0.0:
            var[0] = caps[0]
        denom = math.sqrt(C[0, 0] * C[1, 1]) if np.all(np.isfinite(C)) else 0.0
        rho = float(np.clip(C[0, 1] / denom, -1.0, 1.0)) if denom > 0.0 else 0.0
        c01 = rho * math.sqrt(var[0] * var[1])
        return mu, varpi, np.array([[var[0], c01], [c01, var[1]]])

    def nees(self, x_true_pv: np.ndarray, t_s: float | None = None) -> float:
        """Normalised estimation error squared on [p, v] (6 dof):
        ``e^T P_pv^-1 e`` with ``e = x_true_pv - [p, v]`` (for consistency tests)."""
        est = self.estimate(t_s)
        e = np.asarray(x_true_pv, dtype=float) - np.concatenate([est.p_m, est.v_m_s])
        return float(e @ np.linalg.solve(est.P[0:6, 0:6], e))
