"""Target tracker: filterpy Kalman filters (CV, CA) and an IMM over them.

Parallel navigation copies whatever target velocity it is given (docs/spec/guidance-math.md §8,
§12), so guidance reads a filtered, predicted velocity with covariance from here,
never differenced positions. ENU frame (z up), SI units, time in seconds.

The tracker is put together from these modules:

* :mod:`estimation.motion_models`: the state ``[p, v, a]`` and the models, ``"cv"``
  (constant velocity, 6 states), ``"ca"`` (constant acceleration, 9 states) and
  ``"imm"`` (default: an IMM, filterpy ``IMMEstimator``, over mode 0 = CV embedded in
  the 9 states and mode 1 = CA); their F and Q over the actual interval ``dt``. The
  CV mode covers straight flight with a quiet ``accel_psd``; the CA mode covers turns
  and speed changes (a turning target's centripetal acceleration is slowly varying,
  which the jerk model follows).
* :mod:`estimation.mode_chain`: ``mode_transition[i, j]`` = P(mode ``j`` at ``t + T``
  | mode ``i`` at ``t``), rows sum to 1, scaled to any interval as a continuous-time
  chain ``M(dt) = expm(G dt)``.
* :mod:`estimation.gating`: the innovation gate, the manoeuvre chain and the fading
  factor.
* :mod:`estimation.imm_filters`: the filterpy steps and why the wrapper does what it
  does (filterpy 2.0.0 notes).
* :mod:`estimation.measurement_input`: the checks of a measurement.

Measurements
------------
:meth:`TargetTracker.update` takes a position and optionally a velocity. ``R_p`` is
the FOLLOW_TARGET ``position_cov`` (per-axis variances, m^2; a 3x3 matrix is also
accepted); without it ``position_sigma_m ** 2`` is used on each axis, and
``velocity_sigma_m_s ** 2`` for a velocity (both floored at ``MIN_SIGMA`` so that a
"perfect" mission, sigma = 0, still gives a regular filter).

* **Gating and manoeuvres** (:mod:`estimation.gating`). A measurement above the gate
  is counted in ``counters["gated"]`` and reported by the returned
  :class:`UpdateOutcome`; ``max_consecutive_gated`` in a row re-initialise the track
  (``"reinitialised"``). In a manoeuvre one is fused with a faded prior instead
  (``counters["faded"]``, ``"faded"``).
* **Invalid data.** A NaN/inf time, position, velocity or covariance, a wrong shape or
  a non-positive-definite covariance never reaches the state: counted as
  ``invalid``. A measurement older than the filter's time is counted as
  ``out_of_order`` and dropped (no retrodiction): look ahead with
  ``estimate(t_s)``, which does not move the filter, rather than ``predict_to``.
* **Dropouts.** No measurement means predict only (:meth:`predict_to`; filterpy's
  ``update(None)`` is never called, see :mod:`estimation.imm_filters`). If more than
  ``reinit_gap_s`` (default 10 s; ``None`` disables) passed since the last accepted
  measurement, the next valid one re-initialises the track instead of being fused:
  after such a gap the prediction says little and an old velocity mostly misleads.
* **Initialisation** from the first valid measurement: ``x = [z_p, z_v or 0, 0]`` and
  ``P = diag(R_p, R_v or init_velocity_sigma_m_s^2 I, init_accel_sigma_m_s2^2 I)``.
  With a diffuse velocity prior, the second update gives (in the limit) the two-point
  start ``v = (z_2 - z_1)/dt``, so no separate two-point path exists.
"""

from __future__ import annotations

import math
from typing import Unpack

import numpy as np
from filterpy.kalman import IMMEstimator, KalmanFilter

from estimation.flight_angles import MU_VAR_CAP, VARPI_VAR_CAP, velocity_angles
from estimation.gating import (
    FADE_MAX,
    calm_run,
    chained,
    coherent_with,
    fading_factor,
    gate_thresholds,
    manoeuvring,
)
from estimation.imm_filters import (
    FilterSnapshot,
    filters_of,
    imm_predicted_moments,
    initial_filter,
    predict_filter,
    predict_imm,
    restore,
    snapshot,
    update_filters,
)
from estimation.measurement_input import (
    MIN_SIGMA,
    InvalidMeasurement,
    as_cov3,
    checked_measurement,
)
from estimation.mode_chain import (
    IMM_MODES,
    MODE_PROB_FLOOR,
    mode_generator,
    transition_over,
)
from estimation.motion_models import (
    CV_ACCEL_HOLD_VAR,
    I3,
    F_ca,
    F_cv,
    IntervalCache,
    Q_ca,
    Q_cv,
    Transition,
    block_diag,
    measurement_matrix,
    transitions,
)
from estimation.target_estimate import TargetEstimate
from estimation.tracker_types import (
    ACCEL_PSD_DEFAULT,
    MODELS,
    MeasurementSigmas,
    TrackerOptions,
    UpdateOutcome,
    check_parameters,
    mode_parameters,
)

__all__ = ["ACCEL_PSD_DEFAULT", "CV_ACCEL_HOLD_VAR", "FADE_MAX", "IMM_MODES", "MIN_SIGMA",
           "MODELS", "MODE_PROB_FLOOR", "MU_VAR_CAP", "VARPI_VAR_CAP", "F_ca", "F_cv",
           "MeasurementSigmas", "Q_ca", "Q_cv", "TargetTracker", "TrackerOptions", "UpdateOutcome"]

_DT_CACHE_MAX = 16  # distinct intervals remembered per tracker (F, Q and M(dt))
_Snapshot = tuple[float, FilterSnapshot]  # (filter time, the filters' state)

# the helpers' former private names in this module (tests/unit/estimation/test_tracker_caches.py)
_block_diag = block_diag
_mode_generator = mode_generator
_as_cov3 = as_cov3
_Invalid = InvalidMeasurement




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
        with a fading factor, :mod:`estimation.gating`); ``None`` never fades.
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
        accel = ACCEL_PSD_DEFAULT.get(model, math.nan) if accel_psd is None else accel_psd
        check_parameters(model, accel, jerk_psd, position_sigma_m, velocity_sigma_m_s,
                         gate_prob, max_consecutive_gated, manoeuvre_run, reinit_gap_s,
                         init_velocity_sigma_m_s, init_accel_sigma_m_s2)
        self.model = model
        self.dim_x = 6 if model == "cv" else 9
        self.accel_psd = float(accel)
        self.jerk_psd = float(jerk_psd)
        self.position_sigma_m = float(position_sigma_m)
        self.velocity_sigma_m_s = float(velocity_sigma_m_s)
        self._R_p_default = max(self.position_sigma_m, MIN_SIGMA) ** 2 * I3
        self._R_v_default = max(self.velocity_sigma_m_s, MIN_SIGMA) ** 2 * I3
        self.gate_prob = gate_prob
        self.max_consecutive_gated = int(max_consecutive_gated)
        self.manoeuvre_run = manoeuvre_run
        self.reinit_gap_s = reinit_gap_s
        self.init_velocity_sigma_m_s = float(init_velocity_sigma_m_s)
        self.init_accel_sigma_m_s2 = float(init_accel_sigma_m_s2)
        self._gates = gate_thresholds(gate_prob)
        self._mode_prob0, self.mode_transition = mode_parameters(mode_prob, mode_transition)
        self.mode_transition_dt_s = float(mode_transition_dt_s)
        self._G = mode_generator(self.mode_transition, self.mode_transition_dt_s)

        self.kf: KalmanFilter | IMMEstimator | None = None
        self._fq_cache: IntervalCache[list[Transition]] = IntervalCache(_DT_CACHE_MAX)
        self._M_cache: IntervalCache[np.ndarray] = IntervalCache(_DT_CACHE_MAX)
        self._t = math.nan  # the filter's time (NaN before initialisation)
        self._t_last_update = math.nan
        self._n_gated_run = 0
        self._coherent_run = 0  # gated measurements in a row, each coherent with the last
        self._in_manoeuvre = False
        self._quiet_run = 0  # measurements inside the gate in a row (manoeuvre hysteresis)
        self._last_z: tuple[float, np.ndarray, float] | None = None  # (t, p, tr R_p)
        self.counters = {"updates": 0, "gated": 0, "faded": 0, "invalid": 0, "out_of_order": 0,
                         "reinits": 0, "predictions": 0}

    @classmethod
    def from_measurement_spec(cls, spec: MeasurementSigmas,
                              **kwargs: Unpack[TrackerOptions]) -> TargetTracker:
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
        return None if self.kf is None else self._t

    @property
    def mode_prob(self) -> np.ndarray | None:
        """IMM mode probabilities over ``IMM_MODES`` = (CV, CA); None for cv / ca."""
        if self.model != "imm":
            return None
        if self.kf is None:
            return self._mode_prob0.copy()
        return np.array(self.kf.mu, dtype=float)

    def mode_transition_for(self, dt_s: float) -> np.ndarray:
        """``M(dt) = expm(G dt)`` (:func:`estimation.mode_chain.transition_over`):
        row-stochastic, ``[i, j] = P(j at t+dt | i at t)``; a fresh array, the value
        cached per ``dt`` (a regular measurement rate repeats it)."""
        return self._M_cache.get(float(dt_s), lambda dt: transition_over(self._G, dt)).copy()

    def _live(self) -> KalmanFilter | IMMEstimator:
        """The filter, or RuntimeError before the first valid measurement."""
        if self.kf is None:
            raise RuntimeError("tracker not initialised: no valid measurement yet")
        return self.kf

    def _filters(self) -> list[KalmanFilter]:
        return filters_of(self._live(), self.model == "imm")

    def _FQ(self, dt: float) -> list[Transition]:
        """(F, Q) of each filter over ``dt``, in the order of ``_filters()``; reused
        when ``dt`` repeats exactly (a regular measurement rate: a handful of floats)."""
        return self._fq_cache.get(
            dt, lambda d: transitions(self.model, d, self.accel_psd, self.jerk_psd))

    def _xP(self) -> tuple[np.ndarray, np.ndarray]:
        kf = self._live()
        return np.array(kf.x, dtype=float), np.array(kf.P, dtype=float)

    # ------------------------------------------------------------------- prediction

    def predict_to(self, t_s: float) -> None:
        """Advance the filter to ``t_s`` (predict only: a dropout, or a step without a
        measurement). ``t_s`` earlier than the filter's time is a caller error."""
        kf = self._live()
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
            predict_imm(kf, self.mode_transition_for(dt), FQ)
        else:
            predict_filter(kf, *FQ[0])
        self._t = t_s
        self.counters["predictions"] += 1

    def _predicted(self, t_s: float | None) -> tuple[float, np.ndarray, np.ndarray,
                                                      np.ndarray | None]:
        """(t, x, P, mode_prob) at ``t_s`` without touching the filter."""
        kf = self._live()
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
        x, P, cbar = imm_predicted_moments(kf, self.mode_transition_for(dt), FQ)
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
            t_s, p, v, Rp, Rv = checked_measurement(t_s, p_enu, v_enu, R_p, R_v,
                                                    self._R_p_default, self._R_v_default)
        except (InvalidMeasurement, TypeError, ValueError) as exc:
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
        if v is None or Rv is None:
            z, R = p, Rp
        else:
            z, R = np.concatenate([p, v]), block_diag(Rp, Rv)
        H = measurement_matrix(len(z), self.dim_x)
        x, P = self._xP()
        # y = z - H x ; S = H P H' + R ; NIS = y' S^-1 y  (on the combined prior)
        y = z - H @ x
        S = H @ P @ H.T + R
        nis = float(y @ np.linalg.solve(S, y))
        gate = self._gates.get(len(z))
        coherent = self._last_z is not None and coherent_with(self._last_z, t_s, p, Rp, x, P, v)
        self._last_z = (t_s, p, float(np.trace(Rp)))
        if gate is None or nis <= gate:
            return self._fuse(t_s, z, H, R, nis, gate, 1.0, saved)
        fade = self._gated(coherent, H @ P @ H.T, R, y, gate)
        if fade == 1.0:
            return self._refuse(t_s, p, v, Rp, Rv, nis, gate)
        return self._fuse(t_s, z, H, R, nis, gate, fade, saved)

    def _gated(self, coherent: bool, A: np.ndarray, R: np.ndarray, y: np.ndarray,
               gate: float) -> float:
        """The manoeuvre bookkeeping of a measurement above the gate (``A = H P H^T``
        of the prior, innovation ``y``): the chain (:func:`estimation.gating.chained`)
        and the fading factor applied to the prior covariance, 1.0 if none (refused)."""
        # the chain must start at the track (an accepted measurement) and stay
        # unbroken: a jump away from the track never starts a manoeuvre
        link = bool(chained(coherent, self._coherent_run, self._n_gated_run))
        self._coherent_run = self._coherent_run + 1 if link else 0
        fade = 1.0
        if self.manoeuvre_run is not None and manoeuvring(
                link, self._in_manoeuvre, self._coherent_run, self.manoeuvre_run):
            fade = fading_factor(A, R, y, gate)
        if fade > FADE_MAX:
            self._in_manoeuvre = False
            return 1.0
        if fade > 1.0:
            self._in_manoeuvre = True
            for f in self._filters():
                f.P = fade * f.P
            if self.model == "imm":
                self._live()._compute_state_estimate()
        return fade

    def _refuse(self, t_s: float, p: np.ndarray, v: np.ndarray | None, Rp: np.ndarray,
                Rv: np.ndarray | None, nis: float, gate: float) -> UpdateOutcome:
        """A measurement refused by the gate: counted, or the track re-initialised
        after ``max_consecutive_gated`` in a row. The filter stays predicted to ``t_s``."""
        self._n_gated_run += 1
        if self._n_gated_run >= self.max_consecutive_gated:
            self._initialise(t_s, p, v, Rp, Rv)
            self.counters["reinits"] += 1
            return UpdateOutcome(True, "reinitialised", nis, gate,
                                 f"{self._n_gated_run} consecutive gated measurements")
        self.counters["gated"] += 1
        return UpdateOutcome(False, "gated", nis, gate)

    def _fuse(self, t_s: float, z: np.ndarray, H: np.ndarray, R: np.ndarray, nis: float,
              gate: float | None, fade: float, saved: _Snapshot) -> UpdateOutcome:
        """Update the filter with ``z`` (its prior inflated by ``fade`` if > 1); a
        non-finite posterior restores the snapshot ``saved`` and counts ``invalid``."""
        kf = self._live()
        update_filters(kf, self.model == "imm", z, H, R)
        x, P = self._xP()
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))
                and (self.model != "imm" or np.all(np.isfinite(kf.mu)))):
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
        if self._quiet_run >= calm_run(self.manoeuvre_run):  # hysteresis: calm again
            self._in_manoeuvre = False
        return UpdateOutcome(True, "accepted", nis, gate)

    def _initialise(self, t_s: float, p: np.ndarray, v: np.ndarray | None,
                    Rp: np.ndarray, Rv: np.ndarray | None) -> None:
        x = np.zeros(9)
        x[0:3] = p
        Pv = (self.init_velocity_sigma_m_s**2 * I3) if v is None or Rv is None else Rv
        if v is not None:
            x[3:6] = v
        self.kf = initial_filter(self.model, x, Rp, Pv, self.init_accel_sigma_m_s2**2 * I3,
                                 self._mode_prob0.copy(), self.mode_transition_for(0.0))
        self._t = t_s
        self._t_last_update = t_s
        self._n_gated_run = 0
        self._coherent_run = 0
        self._in_manoeuvre = False
        self._last_z = (t_s, p, float(np.trace(Rp)))
        self.counters["updates"] += 1

    def _snapshot(self) -> _Snapshot:
        return self._t, snapshot(self._live(), self.model == "imm")

    def _restore(self, saved: _Snapshot) -> None:
        restore(self._live(), self.model == "imm", saved[1])
        self._t = saved[0]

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
        by first-order propagation of the 3x3 velocity covariance, each variance capped
        at that of a uniform angle (``MU_VAR_CAP``, ``VARPI_VAR_CAP``) where the
        linearisation breaks down (:func:`estimation.flight_angles.velocity_angles`)."""
        est = self.estimate(t_s)
        return velocity_angles(est.v_m_s, _covariance(est)[3:6, 3:6])

    def nees(self, x_true_pv: np.ndarray, t_s: float | None = None) -> float:
        """Normalised estimation error squared on [p, v] (6 dof):
        ``e^T P_pv^-1 e`` with ``e = x_true_pv - [p, v]`` (for consistency tests)."""
        est = self.estimate(t_s)
        e = np.asarray(x_true_pv, dtype=float) - np.concatenate([est.p_m, est.v_m_s])
        return float(e @ np.linalg.solve(_covariance(est)[0:6, 0:6], e))


def _covariance(est: TargetEstimate) -> np.ndarray:
    """The tracker's estimates always carry their 9x9 ``P``."""
    if est.P is None:  # pragma: no cover - TargetTracker.estimate always sets it
        raise RuntimeError("tracker estimate without a covariance")
    return est.P
