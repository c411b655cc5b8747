"""Batch IMM target tracker: ``n`` independent runs of the IMM tracker in lockstep.

:class:`BatchIMMTracker` is a numpy-vectorised twin of the IMM path of
:class:`estimation.tracker.TargetTracker` (``model="imm"``: CV and CA modes over the
9-state ``[p, v, a]``): the same filter, the same gate and the same bookkeeping, with a
batch axis, so that ``n`` Monte Carlo runs of one mission (the same measurement times,
different noise) are filtered by one set of array operations per measurement instead
of ``n`` Python trackers. Why: campaign throughput. filterpy's ``IMMEstimator`` and
``KalmanFilter`` have no batch axis, and at a few hundred microseconds of Python per
scalar update the tracker dominates a noisy engagement. It is tested against
``TargetTracker`` run by run (tests/unit/estimation/test_batch_tracker.py): estimates, covariances,
accept / gate decisions and counters agree to rounding (~1e-12 relative).

What it computes, per run (as ``TargetTracker`` with filterpy 2.0.0; the notes in
:mod:`estimation.imm_filters` say why the wrapper does each step)
--------------------------------------------------------------------------------
* Prediction over ``dt > 0``: mode probabilities floored, ``M(dt)``, ``cbar = mu M``,
  the mixing, each mode ``x = F x0``, ``P = F P0 F^T + Q``, then ``mu = cbar``
  (:func:`estimation.batch_kernels.mix`, :func:`~estimation.batch_kernels.propagate`).
  ``F``, ``Q`` and ``M(dt)`` are the scalar tracker's own (``_FQ`` and
  ``mode_transition_for`` of an internal ``TargetTracker``), cached per ``dt``.
* The gate on the combined prior (``NIS = y^T S^-1 y`` against
  ``chi2.ppf(gate_prob, dim_z)``) and the manoeuvre chain and fading factor, with the
  rules of :mod:`estimation.gating` shared with the scalar tracker. A refused
  measurement leaves the filter predicted to its time (the scalar code does not
  restore its snapshot on a gated return) and keeps the run's ``_n_gated_run``,
  ``_coherent_run``, ``_quiet_run``, ``_in_manoeuvre`` and ``_last_z`` bookkeeping;
  with ``1 < lambda <= FADE_MAX`` both modes' priors are inflated by ``lambda`` and the
  measurement is fused (``counters["faded"]``), as there.
* The update of each mode with ``z`` (position, or position and velocity), the
  likelihood floored at ``sys.float_info.min``, ``mu = cbar L / sum``
  (:func:`estimation.batch_kernels.kalman`: filterpy's ``K = P H^T S^-1`` and Joseph
  form for this optimal gain, to rounding).
* :meth:`BatchIMMTracker.estimate` is ``TargetTracker.estimate`` at
  ``max(t_s, filter time)`` (``_predicted``; the filter does not move).

Results agree to rounding, not bit for bit (:mod:`estimation.batch_kernels`); a
decision exactly at a threshold (the gate, the coherence reach) could in principle
differ.

Diverted runs
-------------
A run is *diverted* (``diverted[b] = True``; never touched again, its estimates NaN)
at the first measurement this class cannot continue exactly, so that the caller
re-flies the whole run with the scalar ``TargetTracker``:

* a re-initialisation: ``max_consecutive_gated`` gated measurements in a row, or more
  than ``reinit_gap_s`` since the last accepted measurement;
* a non-finite or negative NIS, a mode ``S`` that is not positive definite or a
  non-finite posterior (where the scalar tracker restores its snapshot, counts
  ``invalid`` or falls back to scipy's likelihood).

The ``counters`` of a diverted run stop before
its divert measurement. Input validation is the caller's: measurements are taken as
finite, of the right shapes, with positive variances; one older than a run's filter
time is counted ``out_of_order`` and dropped, as there.

Layout: runs along the last axis of every internal array (mode, state, run), each 9x9
covariance stored as 54 numbers (:mod:`estimation.batch_kernels`).
"""

from __future__ import annotations

import math
from typing import Unpack

import numpy as np

from estimation.batch_kernels import (
    DIAG,
    FULL,
    MEASUREMENTS,
    NS,
    Model,
    combine,
    innovation,
    kalman,
    mix,
    mode_inverses,
    propagate,
    sync_twins,
)
from estimation.gating import (
    FADE_MAX,
    calm_run,
    chained,
    coherence_reach,
    fading_factor,
    manoeuvring,
)
from estimation.motion_models import CV_ACCEL_HOLD_VAR, IntervalCache, kron_factors
from estimation.tracker import MeasurementSigmas, TargetTracker, TrackerOptions

_DT_CACHE_MAX = 64  # distinct intervals remembered (F, Q and M(dt) of both modes)


class BatchIMMTracker:
    """``n`` IMM target trackers (``TargetTracker(model="imm", **tracker_kwargs)``) run
    in lockstep; see the module notes. Index ``b`` of every per-run array is run ``b``.

    Attributes
    ----------
    n : number of runs.
    initialised : (n,) bool, the run has had its first measurement.
    diverted : (n,) bool, runs this class could not continue exactly (module notes);
        never updated again.
    t_s : (n,) filter time of each run [s], NaN before initialisation.
    counters : ``TargetTracker.counters``' keys, each an (n,) int array.
    """

    def __init__(self, n: int, **tracker_kwargs: Unpack[TrackerOptions]) -> None:
        model = tracker_kwargs.pop("model", "imm")
        if model != "imm":
            raise ValueError(f"BatchIMMTracker is the IMM tracker only, not model={model!r}")
        n = int(n)
        if n < 1:
            raise ValueError(f"n must be >= 1, not {n}")
        ref = TargetTracker(**tracker_kwargs)  # "imm"; validates; F, Q, M(dt) and gates
        self._ref = ref
        self.n = n
        self._gates: dict[int, float] = dict(ref._gates)
        self._max_gated = ref.max_consecutive_gated
        self._manoeuvre_run = ref.manoeuvre_run
        self._reinit_gap_s = math.inf if ref.reinit_gap_s is None else ref.reinit_gap_s
        self._rp_default = np.diag(ref._R_p_default)[:, None].copy()  # (3, 1)
        self._rv_default = np.diag(ref._R_v_default)[:, None].copy()
        self._init_var_v = ref.init_velocity_sigma_m_s**2
        self._init_var_a = ref.init_accel_sigma_m_s2**2
        mu0 = np.asarray(ref._mode_prob0, dtype=float)
        self._mu0 = mu0 / np.sum(mu0)  # as IMMEstimator.__init__
        # mode j (0 = CV, 1 = CA) of run b: x[j, :, b], P[j, :, b] (stored), mu[j, b]
        self._x = np.zeros((2, 9, n))
        self._P = np.zeros((2, NS, n))
        self._mu = np.zeros((2, n))
        self.t_s = np.full(n, np.nan)
        self._t_last_update = np.full(n, np.nan)
        self._n_gated_run = np.zeros(n, dtype=np.int64)
        self._coherent_run = np.zeros(n, dtype=np.int64)
        self._quiet_run = np.zeros(n, dtype=np.int64)
        self._in_manoeuvre = np.zeros(n, dtype=bool)
        self._last_t = np.full(n, np.nan)  # _last_z = (t, p, tr R_p)
        self._last_p = np.zeros((3, n))
        self._last_trR = np.zeros(n)
        self.initialised = np.zeros(n, dtype=bool)
        self.diverted = np.zeros(n, dtype=bool)
        self.counters: dict[str, np.ndarray] = {
            k: np.zeros(n, dtype=np.int64) for k in ref.counters}
        self._models: IntervalCache[Model] = IntervalCache(_DT_CACHE_MAX)
        self._work: dict[str, np.ndarray] = {}  # scratch arrays, reused between calls

    @classmethod
    def from_measurement_spec(cls, spec: MeasurementSigmas, n: int,
                              **kwargs: Unpack[TrackerOptions]) -> BatchIMMTracker:
        """Defaults from a mission ``MeasurementSpec`` (``position_sigma_m``,
        ``velocity_sigma_m_s``), as ``TargetTracker.from_measurement_spec``."""
        kwargs.setdefault("position_sigma_m", float(spec.position_sigma_m))
        kwargs.setdefault("velocity_sigma_m_s", float(spec.velocity_sigma_m_s))
        return cls(n, **kwargs)

    # ------------------------------------------------------------------ internals

    def _model(self, dt: float) -> Model:
        """(F1, Q1, M(dt)) of both modes over ``dt``: the Kronecker factors
        (:func:`estimation.motion_models.kron_factors`) of the scalar tracker's own
        ``_FQ(dt)``, and its ``mode_transition_for(dt)``; cached per ``dt``."""
        return self._models.get(
            dt, lambda d: (*kron_factors(self._ref._FQ(d)), self._ref.mode_transition_for(d)))

    def _buf(self, name: str, *shape: int) -> np.ndarray:
        """A scratch array kept between calls (fresh large temporaries cost page
        faults, a sizeable share of an update)."""
        a = self._work.get(name)
        if a is None or a.shape != shape:
            a = self._work[name] = np.empty(shape)
        return a

    def _adopt(self, name: str, P: np.ndarray) -> None:
        """Make ``P`` (all runs) the state covariances; if it is the scratch array
        ``name``, the old state array takes its place there."""
        if self._work.get(name) is P:
            self._work[name] = self._P
        self._P = P

    def _predict(self, x: np.ndarray, P: np.ndarray, mu: np.ndarray, dt: float,
                 sync: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``TargetTracker.predict_to`` over ``dt > 0``: (x, P, mu = cbar); P is the
        scratch array "Pp"."""
        model = self._model(dt)
        m = x.shape[-1]
        P0 = self._buf("P0", 2, NS, m)
        x0, cbar = mix(x, P, mu, model[2], P0, self._buf("tmp", 2, NS, m),
                       self._buf("DD", NS, m))
        Pp = self._buf("Pp", 2, NS, m)
        xp = propagate(x0, P0, model, Pp)
        if sync:
            sync_twins(Pp)
        return xp, Pp, cbar

    def _predicted(self, ix: slice | np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Combined (x (9, m), P (54, m), a scratch array) of runs ``ix`` ``dt >= 0``
        ahead, as ``TargetTracker._predicted``."""
        x, P, mu = self._x[..., ix], self._P[..., ix], self._mu[..., ix]
        if dt > 0.0:
            x, P, mu = self._predict(x, P, mu, dt, sync=False)
        m = x.shape[-1]
        Pc = self._buf("Pc", NS, m)
        return combine(x, P, mu, Pc, self._buf("DD", NS, m)), Pc

    def _initialise(self, rows: np.ndarray, t: float, p: np.ndarray, v: np.ndarray | None,
                    rp: np.ndarray) -> None:
        """``TargetTracker._initialise`` of ``rows``: x = [z_p, z_v or 0, 0],
        P = diag(R_p, R_v or init_velocity_sigma^2, CV hold / init_accel_sigma^2)."""
        k = len(rows)
        x = np.zeros((9, k))
        x[0:3] = p[rows].T
        rpk = np.broadcast_to(rp if rp.shape[1] == 1 else rp[:, rows], (3, k))
        var = np.empty((2, 9, k))
        var[:, 0:3] = rpk
        if v is not None:
            x[3:6] = v[rows].T
            var[:, 3:6] = self._rv_default
        else:
            var[:, 3:6] = self._init_var_v
        var[0, 6:9] = CV_ACCEL_HOLD_VAR
        var[1, 6:9] = self._init_var_a
        P = np.zeros((2, NS, k))
        P[:, DIAG] = var
        self._x[..., rows] = x
        self._P[..., rows] = P
        self._mu[:, rows] = self._mu0[:, None]
        self.t_s[rows] = t
        self._t_last_update[rows] = t
        self._n_gated_run[rows] = 0
        self._coherent_run[rows] = 0
        self._in_manoeuvre[rows] = False
        self._last_t[rows] = t
        self._last_p[:, rows] = p[rows].T
        self._last_trR[rows] = rpk[0] + rpk[1] + rpk[2]
        self.initialised[rows] = True
        self.counters["updates"][rows] += 1

    # ------------------------------------------------------------------- update

    def update(self, t_s: float, p_enu: np.ndarray, v_enu: np.ndarray | None,
               R_p_diag: np.ndarray | None, active: np.ndarray) -> np.ndarray:
        """Fuse one measurement time ``t_s`` [s] into the runs ``active & ~diverted``:
        ENU positions ``p_enu`` (n, 3) [m], velocities ``v_enu`` (n, 3) [m/s] or None,
        per-axis position variances ``R_p_diag`` (3,) or (n, 3) [m^2] or None
        (``position_sigma_m^2``; a velocity's are ``velocity_sigma_m_s^2``), as
        ``TargetTracker.update(t_s, p, v, R_p_diag)`` run by run. Returns ``accepted``
        (n,) bool: initialised or fused (False where gated, out of order, diverted or
        not touched)."""
        n = self.n
        t = float(t_s)
        active = np.asarray(active, dtype=bool)
        if active.shape != (n,):
            raise ValueError(f"active must have shape ({n},), not {active.shape}")
        todo = active & ~self.diverted
        accepted = np.zeros(n, dtype=bool)
        if not todo.any():
            return accepted
        p = np.asarray(p_enu, dtype=float)
        v = None if v_enu is None else np.asarray(v_enu, dtype=float)
        if p.shape != (n, 3) or (v is not None and v.shape != (n, 3)):
            raise ValueError(f"p_enu and v_enu must have shape ({n}, 3)")
        if R_p_diag is None:
            rp = self._rp_default
        else:
            rp = np.asarray(R_p_diag, dtype=float)
            rp = rp.T if rp.ndim == 2 else rp[:, None]  # (3, n) or (3, 1)

        new = todo & ~self.initialised
        if new.any():
            self._initialise(np.flatnonzero(new), t, p, v, rp)
            accepted |= new
            todo &= ~new
            if not todo.any():
                return accepted
        # out of order (dropped), or a gap of more than reinit_gap_s (re-initialises)
        late = todo & (t < self.t_s)
        gap = todo & (t - self._t_last_update > self._reinit_gap_s)
        if late.any() or gap.any():
            self.counters["out_of_order"][late] += 1
            gap &= ~late
            self.diverted |= gap
            todo &= ~(late | gap)
        rows = np.flatnonzero(todo)
        if len(rows):
            with np.errstate(all="ignore"):  # non-finite results divert (module notes)
                self._step(rows, t, p, v, rp, accepted)
        return accepted

    def _step(self, rows: np.ndarray, t: float, p: np.ndarray, v: np.ndarray | None,
              rp: np.ndarray, accepted: np.ndarray) -> None:
        """Predict, gate and update the initialised runs ``rows`` (filter time <= t)."""
        every = len(rows) == self.n
        ix: slice | np.ndarray = slice(None) if every else rows
        x, P, mu, predicted = self._predict_rows(ix, rows, t)

        # ---- the measurement, runs along the last axis
        pz = p[ix].T  # (3, m)
        rpz = rp if rp.shape[1] == 1 else rp[:, ix]  # (3, m) or (3, 1)
        if v is None:
            z, r = pz, rpz
        else:
            z = np.concatenate([pz, v[ix].T])
            r = np.concatenate(np.broadcast_arrays(rpz, self._rv_default))
        mi = MEASUREMENTS[len(z)]
        S, Si, det, xc, yc, D, nis = innovation(x, P, mu, z, r, mi, self._buf)
        divert = ~(np.minimum(nis, det[0]) >= 0.0)  # NaN, or S not positive definite
        gate = self._gates.get(mi.dz)
        gated = divert.copy() if gate is None else (nis > gate) | divert
        faded: np.ndarray | None = None
        upd: np.ndarray | None = None  # the runs updated; None: every run
        trR = rpz[0] + rpz[1] + rpz[2]
        if gated.any():
            gated &= ~divert
            if gate is not None and gated.any():
                lam = self._refuse(ix, rows, gated, divert, t, pz, trR, z, r, xc, D, P, mu,
                                   S, yc, gate)
                faded = lam > 1.0
                if faded.any():  # a manoeuvre: both modes' priors inflated by lambda
                    P[..., faded] *= lam[faded]
                    Si, det = mode_inverses(P, r, mi, S, self._buf)
            upd = ~(gated | divert)
        if faded is not None and not faded.any():
            faded = None
        self._last_t[ix] = t  # _last_z = (t, p, tr R_p)
        self._last_p[:, ix] = pz
        self._last_trR[ix] = trR

        # ---- update of both modes (computed for every run, kept where inside the gate)
        m, nr = len(rows), 9 - mi.dz
        Pn = self._buf("Pn", 2, NS, m)
        xn, mun, ok = kalman(x, P, mu, z, r, Si[1:], det[1:], mi, Pn,
                             self._buf(f"rhs{mi.dz}", 2, mi.dz, nr + 1, m),
                             self._buf(f"W{mi.dz}", 2, mi.dz, nr + 1, m),
                             self._buf(f"Frr{mi.dz}", 2, nr, nr, m))
        if not ok.all():
            divert |= ~ok
            upd = ok if upd is None else upd & ok
        if upd is None:  # the usual case: every run updated
            self._store(ix, every, (xn, Pn, mun), "Pn")
            self._accepted(ix, t, accepted, None)
        else:
            if predicted:  # runs refused stay predicted to t
                x[..., upd], P[..., upd], mu[..., upd] = xn[..., upd], Pn[..., upd], mun[..., upd]
                self._store(ix, every, (x, P, mu), "Pp")
            else:
                k = rows[upd]
                self._x[..., k], self._P[..., k], self._mu[..., k] = (
                    xn[..., upd], Pn[..., upd], mun[..., upd])
            self.diverted[rows[divert]] = True
            self._accepted(rows[upd], t, accepted,
                           None if faded is None else (rows[faded & upd], rows[upd & ~faded]))

    def _predict_rows(self, ix: slice | np.ndarray, rows: np.ndarray, t: float,
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """``predict_to(t)`` of the runs ``ix`` (= ``rows``) whose filter time is
        earlier: (x, P, mu, whether any run was predicted); the state arrays are not
        written (the caller stores what it keeps)."""
        x, P, mu = self._x[..., ix], self._P[..., ix], self._mu[..., ix]
        dt = t - self.t_s[ix]
        lo, hi = float(dt.min()), float(dt.max())
        if not hi > 0.0:
            return x, P, mu, False
        if lo == hi:  # every run at the same time (the usual case)
            x, P, mu = self._predict(x, P, mu, lo)
            self.counters["predictions"][ix] += 1
        else:
            x, P, mu = x.copy(), P.copy(), mu.copy()
            pred = dt > 0.0
            for g in np.unique(dt[pred]):
                sel = np.flatnonzero(dt == g)
                x[..., sel], P[..., sel], mu[..., sel] = self._predict(
                    x[..., sel], P[..., sel], mu[..., sel], float(g))
            self.counters["predictions"][rows[pred]] += 1
        self.t_s[ix] = t
        return x, P, mu, True

    def _store(self, ix: slice | np.ndarray, every: bool,
               state: tuple[np.ndarray, np.ndarray, np.ndarray], scratch: str) -> None:
        """Write (x, P, mu) of the runs ``ix``; for all runs the arrays are adopted (P
        is the scratch array ``scratch``), not copied."""
        x, P, mu = state
        if every:
            self._x, self._mu = x, mu
            self._adopt(scratch, P)
        else:
            self._x[..., ix], self._P[..., ix], self._mu[..., ix] = x, P, mu

    def _accepted(self, urows: slice | np.ndarray, t: float, accepted: np.ndarray,
                  faded: tuple[np.ndarray, np.ndarray] | None) -> None:
        """The bookkeeping of the runs ``urows`` fused at ``t`` (``TargetTracker._fuse``);
        ``faded`` = (runs fused with a fading factor, the others) when any was."""
        accepted[urows] = True
        self._n_gated_run[urows] = 0
        self._t_last_update[urows] = t
        self.counters["updates"][urows] += 1
        if faded is not None:  # fused with a fading factor: in a manoeuvre
            frows, urows = faded
            self._quiet_run[frows] = 0
            self._in_manoeuvre[frows] = True
            self.counters["faded"][frows] += 1
        self._coherent_run[urows] = 0
        self._quiet_run[urows] += 1  # inside the gate: calm again after manoeuvre_run
        self._in_manoeuvre[urows] &= self._quiet_run[urows] < calm_run(self._manoeuvre_run)

    def _refuse(self, ix: slice | np.ndarray, rows: np.ndarray, gated: np.ndarray,
                divert: np.ndarray, t: float, pz: np.ndarray, trR: np.ndarray,
                z: np.ndarray, r: np.ndarray, xc: np.ndarray, D: np.ndarray, P: np.ndarray,
                mu: np.ndarray, S: np.ndarray, yc: np.ndarray, gate: float) -> np.ndarray:
        """The gated path of ``TargetTracker.update`` for the runs ``gated`` (updated in
        place, with ``divert``): ``_coherent``, the ``chained`` / ``_coherent_run``
        bookkeeping, a fade, ``_n_gated_run`` and a re-initialisation (diverts) or a
        refusal (``counters["gated"]``). Returns the fading factor per run (1.0 where
        none applies); a run with ``lambda > 1`` is fused, not refused."""
        dz = len(z)
        # _coherent against _last_z (before the caller overwrites it)
        dt_z = np.maximum(t - self._last_t[ix], 0.0)
        speed = np.sqrt((xc[3:6] * xc[3:6]).sum(axis=0))
        if dz == 6:  # a dithering target's mean velocity understates its speed
            speed = np.maximum(speed, np.sqrt((z[3:6] * z[3:6]).sum(axis=0)))
        Dv = D[3:6]
        trPv = (mu[0] * P[0, DIAG[3:6]] + mu[1] * P[1, DIAG[3:6]]
                + (mu[0] * mu[1]) * (Dv * Dv)).sum(axis=0)
        allowed = coherence_reach(self._last_trR[ix], trR, speed, trPv, dt_z)
        dp = pz - self._last_p[:, ix]
        coherent = np.sqrt((dp * dp).sum(axis=0)) <= allowed

        n_gated = self._n_gated_run[ix]
        c_run = self._coherent_run[ix]
        link = chained(coherent, c_run, n_gated)
        c_run = np.where(gated, np.where(link, c_run + 1, 0), c_run)
        self._coherent_run[ix] = c_run
        lam = np.ones(len(rows))
        if self._manoeuvre_run is not None:  # _manoeuvring(coherent)
            in_m = self._in_manoeuvre[ix]
            for b in np.flatnonzero(gated & manoeuvring(link, in_m, c_run,
                                                        self._manoeuvre_run)):
                R = np.diag(np.broadcast_to(r, (dz, len(rows)))[:, b])
                A = S[0, :, b].reshape(dz, dz) - R  # H P H^T of the combined prior
                fade = fading_factor(A, R, yc[:, b], gate)
                if fade > FADE_MAX:  # too far for a manoeuvre: refused, manoeuvre over
                    self._in_manoeuvre[rows[b]] = False
                elif fade > 1.0:
                    lam[b] = fade
        gated &= lam == 1.0
        refused = gated & ~divert
        n_gated = np.where(refused, n_gated + 1, n_gated)
        self._n_gated_run[ix] = n_gated
        divert |= refused & (n_gated >= self._max_gated)  # it re-initialises
        refused &= ~divert
        gated &= ~divert
        self.counters["gated"][rows[refused]] += 1
        return lam

    # ------------------------------------------------------------------ outputs

    def estimate(self, t_s: float, rows: np.ndarray | None = None,
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(p (m, 3), v (m, 3), a (m, 3), P (m, 9, 9)) of ``rows`` (indices or a mask;
        default all), each at ``max(t_s, its filter time)``: run by run
        ``TargetTracker.estimate(max(t_s, tracker.t_s))``; the filter does not move.
        NaN for runs not initialised or diverted. The arrays are new (transposed
        views of new arrays, not C-contiguous)."""
        t = float(t_s)
        idx: np.ndarray | None = None
        if rows is not None:
            idx = np.asarray(rows)
            idx = np.flatnonzero(idx) if idx.dtype == bool else idx.astype(np.intp, copy=False)
        ix: slice | np.ndarray = slice(None) if idx is None else idx
        m = self.n if idx is None else len(idx)
        valid = (self.initialised & ~self.diverted)[ix]
        dt = np.maximum(t - self.t_s[ix], 0.0)  # NaN where not initialised
        if m and valid.all() and dt.min() == dt.max():
            x, Pc = self._predicted(ix, float(dt[0]))
            P = Pc[FULL]
        else:
            x = np.full((9, m), np.nan)
            P = np.full((81, m), np.nan)
            vrows = np.flatnonzero(valid)
            for g in np.unique(dt[vrows]):
                sel = vrows[dt[vrows] == g]
                x[:, sel], Pc = self._predicted(sel if idx is None else idx[sel], float(g))
                P[:, sel] = Pc[FULL]
        x = x.T
        return x[:, 0:3], x[:, 3:6], x[:, 6:9], P.T.reshape(m, 9, 9)
