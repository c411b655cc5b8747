"""Batch IMM target tracker: ``n`` independent runs of the IMM tracker in lockstep.

:class:`BatchIMMTracker` is a numpy-vectorised twin of the IMM path of
:class:`estimation.tracker.TargetTracker` (``model="imm"``: CV and CA modes over the
9-state ``[p, v, a]``): the same filter, the same gate and the same bookkeeping, with a
batch axis, so that ``n`` Monte Carlo runs of one mission (the same measurement times,
different noise) are filtered by one set of array operations per measurement instead
of ``n`` Python trackers. Why: campaign throughput. filterpy's ``IMMEstimator`` and
``KalmanFilter`` have no batch axis, and at a few hundred microseconds of Python per
scalar update the tracker dominates a noisy engagement. It is tested against
``TargetTracker`` run by run (tests/estimation/test_batch_tracker.py): estimates, covariances,
accept / gate decisions and counters agree to rounding (~1e-12 relative).

What it computes, per run (as ``TargetTracker`` with filterpy 2.0.0; the notes in
``estimation/tracker.py`` say why the wrapper does each step)
--------------------------------------------------------------------------------
* Prediction over ``dt > 0``: mode probabilities floored (``_floored``), ``M(dt)``
  (``mode_transition_for``), ``cbar = mu M``, mixing weights
  ``omega_ij = M_ij mu_i / cbar_j``, mixed states and covariances, each mode
  ``x = F x0``, ``P = F P0 F^T + Q``, then ``mu = cbar``. ``F``, ``Q`` and ``M(dt)`` are
  the scalar tracker's own (``_FQ`` and ``mode_transition_for`` of an internal
  ``TargetTracker``), cached per ``dt``.
* The gate on the combined prior: ``NIS = y^T S^-1 y`` against
  ``chi2.ppf(gate_prob, dim_z)``. A refused measurement leaves the filter predicted to
  its time (the scalar code does not restore its snapshot on a gated return) and keeps
  the run's ``_n_gated_run``, ``_coherent_run`` (``_coherent`` and the ``chained``
  rule), ``_quiet_run``, ``_in_manoeuvre`` and ``_last_z`` bookkeeping.
* A manoeuvre (``_manoeuvring``: a chain of ``manoeuvre_run`` coherent gated
  measurements, or one already under way): the fading factor ``lambda`` of the scalar
  tracker's own ``_fading_factor``; with ``1 < lambda <= FADE_MAX`` both modes' priors
  are inflated by ``lambda`` and the measurement is fused (``counters["faded"]``), as
  there.
* The update of each mode with ``z`` (position, or position and velocity), the
  likelihood ``exp(log N(y; 0, S))`` floored at ``sys.float_info.min``,
  ``mu = cbar L / sum``. The posterior is written in the blocks of the measured (``z``)
  and other (``r``) states (see :meth:`BatchIMMTracker._kalman`), which equals
  filterpy's ``K = P H^T S^-1`` and Joseph form for this optimal gain to rounding.
* :meth:`BatchIMMTracker.estimate` is ``TargetTracker.estimate`` at
  ``max(t_s, filter time)`` (``_predicted``; the filter does not move).

The order of operations differs from filterpy's (two-mode identities, closed-form
3x3 / block 6x6 inverses, the batch folded into matrix products), so results agree to
rounding, not bit for bit; a decision exactly at a threshold (the gate, ``_coherent``)
could in principle differ.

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

Layout: runs along the last axis of every internal array (mode, state, run), and each
9x9 covariance stored as 54 numbers (see ``_ROW``), so that a per-run small-matrix
operation is a few whole-batch numpy operations.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable

import numpy as np

from estimation.tracker import (
    CV_ACCEL_HOLD_VAR,
    FADE_MAX,
    MODE_PROB_FLOOR,
    TargetTracker,
    _fading_factor,
)

_LOG_2PI = math.log(2.0 * math.pi)
_LIKELIHOOD_FLOOR = sys.float_info.min  # filterpy's floor of KalmanFilter.likelihood
_DT_CACHE_MAX = 64  # distinct intervals remembered (F, Q and M(dt) of both modes)

# ------------------------------------------------------------------ covariance storage
# A run's 9x9 covariance is 54 numbers along axis -2 (the runs along the last axis):
# entry k = 6 (3 I + J) + q holds P[3 I + alpha, 3 J + beta] for the state types I, J
# (0 = p, 1 = v, 2 = a) and the axis pair q = (alpha, beta), alpha <= beta, diagonal
# pairs first. F = kron(F1, I3) and Q = kron(Q1, I3), so F P F^T + Q maps the 3x3 type
# block M of each axis pair to F1 M F1^T (+ Q1 on the diagonal pairs), products over
# the type axes for the whole batch (_propagate). The blocks of the diagonal
# pairs are symmetric and hold their off-diagonal entries twice (twins).
_PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
_NS = 9 * len(_PAIRS)
_ROW = np.array([3 * i + _PAIRS[q][0] for i in range(3) for _ in range(3) for q in range(6)])
_COL = np.array([3 * j + _PAIRS[q][1] for _ in range(3) for j in range(3) for q in range(6)])
_STORE = np.empty((9, 9), dtype=np.intp)  # the entry holding P[r, c] (the first twin)
for _k in reversed(range(_NS)):
    _STORE[_ROW[_k], _COL[_k]] = _STORE[_COL[_k], _ROW[_k]] = _k
del _k
_TWIN_IJ = np.array([1, 2, 5])  # type blocks 3 I + J with I < J ...
_TWIN_JI = np.array([3, 6, 7])  # ... and 3 J + I: equal on the diagonal pairs q < 3
_DIAG = _STORE[np.arange(9), np.arange(9)]
_FULL = _STORE.reshape(-1)  # stored -> 9x9 (flat)

# cofactors of a flat 3x3: C_ij = A[i1, j1] A[i2, j2] - A[i1, j2] A[i2, j1] (i1 = i + 1 ...)
_N1, _N2 = (1, 2, 0), (2, 0, 1)
_COF_A = np.array([3 * _N1[i] + _N1[j] for i in range(3) for j in range(3)]
                  + [3 * _N1[i] + _N2[j] for i in range(3) for j in range(3)])
_COF_B = np.array([3 * _N2[i] + _N2[j] for i in range(3) for j in range(3)]
                  + [3 * _N2[i] + _N1[j] for i in range(3) for j in range(3)])
_T9 = np.array([3 * j + i for i in range(3) for j in range(3)])  # flat transpose


class _MeasurementIndex:
    """Where an update with ``H`` selecting the first ``dz`` states (3: p; 6: p and v)
    reads and writes the stored covariance (``z`` the measured states, ``r`` the rest).
    Twins read the same numbers, so that they stay equal."""

    def __init__(self, dz: int) -> None:
        nr = 9 - dz
        self.dz = dz
        self.S = _STORE[:dz, :dz].reshape(-1)  # H P H^T, flat (dz * dz)
        self.Pzr = _STORE[:dz, dz:]  # P_zr (dz, 9 - dz)
        self.diag = np.arange(dz) * (dz + 1)  # the diagonal of a flat dz x dz
        row, col = _ROW[_STORE[_ROW, _COL]], _COL[_STORE[_ROW, _COL]]  # canonical
        in_z = np.less(row, dz), np.less(col, dz)
        zz = np.flatnonzero(in_z[0] & in_z[1])
        self.zz = zz
        self.zz_S = row[zz] * dz + col[zz]  # into the flat S^-1
        self.zz_a, self.zz_b = row[zz], col[zz]
        self.zz_on_diag = (row[zz] == col[zz])[:, None]
        zr = np.flatnonzero(in_z[0] ^ in_z[1])
        z_of, r_of = np.where(in_z[0], row, col)[zr], np.where(in_z[0], col, row)[zr]
        self.zr = zr
        self.zr_W = z_of * nr + (r_of - dz)  # into the flat R S^-1 P_zr (dz * nr)
        rr = np.flatnonzero(~in_z[0] & ~in_z[1])
        self.rr = rr
        self.rr_F = (row[rr] - dz) * nr + (col[rr] - dz)  # into the flat P_zr^T S^-1 P_zr


_MEAS = {dz: _MeasurementIndex(dz) for dz in (3, 6)}

Model = tuple[np.ndarray, np.ndarray, np.ndarray]  # F1 (2, 3, 3), Q1 (2, 3, 3), M(dt) (2, 2)
Buf = Callable[..., np.ndarray]  # (name, *shape) -> a scratch array


# ------------------------------------------------------------------ batch kernels
# x (2, 9, m), P (2, 54, m), mu (2, m): mode j = 0 (CV), 1 (CA) of m runs.


def _mix(x: np.ndarray, P: np.ndarray, mu: np.ndarray, M: np.ndarray, P0: np.ndarray,
         tmp: np.ndarray, DD: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """IMM interaction: (x0 (2, 9, m), cbar (2, m)); the mixed covariances go to ``P0``
    (2, 54, m) (``tmp`` (2, 54, m), ``DD`` (54, m): scratch).

    ``mu`` floored (``_floored``), ``cbar_j = sum_i mu_i M_ij``, ``omega_ij = M_ij mu_i /
    cbar_j`` and ``x0_j = sum_i omega_ij x_i`` as filterpy; with two modes and
    ``omega_0j + omega_1j = 1``, filterpy's ``P0_j = sum_i omega_ij (P_i + d_ij d_ij^T)``
    (``d_ij = x_i - x0_j``) is ``omega_0j P_0 + omega_1j P_1 + omega_0j omega_1j D D^T``
    with ``D = x_0 - x_1``: the same to rounding, with a quarter of the arithmetic."""
    mu = np.maximum(mu, MODE_PROB_FLOOR)
    mu /= mu[0] + mu[1]
    om = M[:, :, None] * mu[:, None, :]  # M_ij mu_i   (2i, 2j, m)
    cbar = om[0] + om[1]
    om /= cbar
    x0 = np.einsum("ijm,ikm->jkm", om, x)
    D = x[0] - x[1]
    np.take(D, _ROW, axis=0, out=DD, mode="clip")
    DD *= D[_COL]
    w0, w1 = om[0][:, None], om[1][:, None]  # omega_0j, omega_1j   (2j, 1, m)
    np.multiply(w0 * w1, DD, out=P0)
    np.multiply(w0, P[0], out=tmp)
    P0 += tmp
    np.multiply(w1, P[1], out=tmp)
    P0 += tmp
    return x0, cbar


def _propagate(x0: np.ndarray, P0: np.ndarray, model: Model, Pp: np.ndarray) -> np.ndarray:
    """Each mode's ``F x0``; ``F P0 F^T + Q`` goes to ``Pp`` (2, 54, m) (twins not yet
    equal).

    ``F = kron(F1, I3)`` and ``Q = kron(Q1, I3)``: each axis pair's 3x3 type block
    ``B`` becomes ``F1 B F1^T`` (+ ``Q1`` on the diagonal pairs). Written as products
    and sums over the short type axes, never a BLAS call over the runs: a BLAS kernel
    rounds a column by where it falls in its blocking, which would make a run's result
    depend on how many others share its chunk (tested: a run is the same bit for bit
    whatever its chunk)."""
    F1, Q1, _ = model  # (2, 3, 3) each
    m = x0.shape[-1]
    B = P0.reshape(2, 3, 3, 6, m)  # [mode, I, J, axis pair, run]
    A = np.sum(F1[:, :, :, None, None, None] * B[:, None], axis=2)  # F1 B
    out = Pp.reshape(2, 3, 3, 6, m)
    np.sum(A[:, :, None] * F1[:, None, :, :, None, None], axis=3, out=out)  # (F1 B) F1^T
    out[:, :, :, 0:3] += Q1[:, :, :, None, None]
    xp = np.sum(F1[:, :, :, None, None] * x0.reshape(2, 1, 3, 3, m), axis=2)
    return xp.reshape(2, 9, m)


def _sync_twins(P: np.ndarray) -> None:
    """Copy the first twin of each twice-stored entry onto the second, in place."""
    P4 = P.reshape(2, 9, 6, P.shape[-1])
    P4[:, _TWIN_JI, 0:3] = P4[:, _TWIN_IJ, 0:3]


def _combine(x: np.ndarray, P: np.ndarray, mu: np.ndarray, Pc: np.ndarray,
             tmp: np.ndarray) -> np.ndarray:
    """filterpy's ``_compute_state_estimate``: the combined x (9, m); the combined P
    goes to ``Pc`` (54, m) (``tmp`` (54, m) scratch): ``sum_j mu_j (P_j + d_j d_j^T)`` as
    ``mu_0 P_0 + mu_1 P_1 + mu_0 mu_1 D D^T`` (``mu_0 + mu_1 = 1``; see :func:`_mix`)."""
    xc = np.einsum("jm,jkm->km", mu, x)
    D = x[0] - x[1]
    np.take(D, _ROW, axis=0, out=Pc, mode="clip")
    np.take(D, _COL, axis=0, out=tmp, mode="clip")
    Pc *= tmp
    Pc *= mu[0] * mu[1]
    np.multiply(mu[0], P[0], out=tmp)
    Pc += tmp
    np.multiply(mu[1], P[1], out=tmp)
    Pc += tmp
    return xc


def _inv3(A: np.ndarray, symmetric: bool, buf: Buf, tag: str,
          ) -> tuple[np.ndarray, np.ndarray]:
    """Inverse (adjugate / det; a scratch array) and determinant of a stack (..., 9, m)
    of flat 3x3 (a symmetric matrix has a symmetric cofactor matrix: no transpose)."""
    lead, m = A.shape[:-2], A.shape[-1]
    g = np.take(A, _COF_A, axis=-2, out=buf(tag + "g", *lead, 18, m), mode="clip")
    h = np.take(A, _COF_B, axis=-2, out=buf(tag + "h", *lead, 18, m), mode="clip")
    g *= h
    cof = np.subtract(g[..., :9, :], g[..., 9:, :], out=buf(tag + "c", *lead, 9, m))
    np.multiply(A[..., 0:3, :], cof[..., 0:3, :], out=h[..., 0:3, :])
    det = h[..., 0, :] + h[..., 1, :]
    det += h[..., 2, :]
    if not symmetric:
        cof = np.take(cof, _T9, axis=-2, out=buf(tag + "t", *lead, 9, m), mode="clip")
    cof /= det[..., None, :]
    return cof, det


def _inv6(S: np.ndarray, buf: Buf) -> tuple[np.ndarray, np.ndarray]:
    """Inverse (a scratch array) and determinant of a stack (..., 36, m) of flat
    symmetric 6x6, by 3x3 blocks ``[[A, B], [B^T, C]]`` (the Schur complement
    ``C - B^T A^-1 B`` of ``A``)."""
    lead, m = S.shape[:-2], S.shape[-1]
    S6 = S.reshape(*lead, 6, 6, m)
    B, C = S6[..., :3, 3:, :], S6[..., 3:, 3:, :]
    A = buf("6A", *lead, 9, m)
    A.reshape(*lead, 3, 3, m)[...] = S6[..., :3, :3, :]
    Ai, det_a = _inv3(A, True, buf, "6a")
    Ai = Ai.reshape(*lead, 3, 3, m)
    AiB = np.einsum("...abm,...bcm->...acm", Ai, B, out=buf("6AiB", *lead, 3, 3, m))
    Sch = np.einsum("...bam,...bcm->...acm", B, AiB, out=buf("6Sch", *lead, 3, 3, m))
    np.subtract(C, Sch, out=Sch)
    Si22, det_s = _inv3(Sch.reshape(*lead, 9, m), False, buf, "6s")
    Si22 = Si22.reshape(*lead, 3, 3, m)
    # S^-1 = [[Ai + X AiB^T, -X], [-X^T, Si22]],  X = AiB Si22
    X = np.einsum("...abm,...bcm->...acm", AiB, Si22, out=buf("6X", *lead, 3, 3, m))
    out = buf("6Si", *lead, 6, 6, m)
    np.einsum("...abm,...cbm->...acm", X, AiB, out=out[..., :3, :3, :])
    out[..., :3, :3, :] += Ai
    np.negative(X, out=out[..., :3, 3:, :])
    np.negative(X.swapaxes(-3, -2), out=out[..., 3:, :3, :])
    out[..., 3:, 3:, :] = Si22
    det_a *= det_s
    return out.reshape(S.shape), det_a


def _kalman(x: np.ndarray, P: np.ndarray, mu: np.ndarray, z: np.ndarray, r: np.ndarray,
            Si: np.ndarray, det: np.ndarray, mi: _MeasurementIndex, out: np.ndarray,
            rhs: np.ndarray, W: np.ndarray, Frr: np.ndarray,
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``IMMEstimator.update(z)`` with ``H`` selecting the first ``dz`` states and
    ``R = diag(r)`` (``r`` (dz, m) or (dz, 1)), given each mode's flat ``S^-1`` ``Si``
    (2, dz * dz, m) and ``det S`` (2, m); the prior mode probabilities ``mu`` are
    ``cbar``. Returns (x, mu, ok (m,): S positive definite, finite); the posterior
    covariances go to ``out`` (2, 54, m), which must not be ``P`` (``rhs``, ``W``
    (2, dz, 10 - dz, m) and ``Frr`` (2, 9 - dz, 9 - dz, m): scratch).

    With ``z`` the measured states and ``r`` the others, ``S = P_zz + R`` and
    ``K = P H^T S^-1``, the posterior ``x + K y``, ``P - K H P`` (filterpy's Joseph form
    for this optimal gain) is, in blocks::

        x_z = z - R S^-1 y                 x_r = x_r + P_zr^T S^-1 y
        P_zz = R - R S^-1 R                P_zr = R S^-1 P_zr
        P_rr = P_rr - P_zr^T S^-1 P_zr
    """
    dz, m = mi.dz, x.shape[-1]
    nr = 9 - dz
    Pzr, y = rhs[:, :, :nr], rhs[:, :, nr]
    Pzr[...] = P[:, mi.Pzr]
    np.subtract(z, x[:, :dz], out=y)
    np.einsum("jabm,jbcm->jacm", Si.reshape(2, dz, dz, m), rhs, out=W)  # S^-1 [P_zr | y]
    u, Wzr = W[:, :, nr], W[:, :, :nr]
    xn = np.empty_like(x)
    np.multiply(r, u, out=xn[:, :dz])
    np.subtract(z, xn[:, :dz], out=xn[:, :dz])
    np.add(x[:, dz:], np.einsum("jbcm,jbm->jcm", Pzr, u), out=xn[:, dz:])
    zz = Si[:, mi.zz_S]
    zz *= -(r[mi.zz_a] * r[mi.zz_b])
    zz += np.where(mi.zz_on_diag, r[mi.zz_a], 0.0)
    out[:, mi.zz] = zz
    np.einsum("jbcm,jbdm->jcdm", Pzr, Wzr, out=Frr)  # P_zr^T S^-1 P_zr
    out[:, mi.rr] = P[:, mi.rr] - Frr.reshape(2, nr * nr, m)[:, mi.rr_F]
    Wzr *= r[:, None]  # R S^-1 P_zr
    out[:, mi.zr] = Wzr.reshape(2, dz * nr, m)[:, mi.zr_W]
    # likelihood exp(log N(y; 0, S)) floored at sys.float_info.min, mu = cbar L / sum
    ll = np.einsum("jbm,jbm->jm", y, u)
    ll += np.log(det)  # NaN / -inf where det S <= 0
    ok = np.isfinite(ll).all(axis=0)
    ll += dz * _LOG_2PI
    ll *= -0.5
    lik = np.exp(ll)
    np.copyto(lik, _LIKELIHOOD_FLOOR, where=lik == 0.0)
    lik *= mu
    lik /= lik[0] + lik[1]
    return xn, lik, ok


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

    def __init__(self, n: int, **tracker_kwargs: object) -> None:
        model = tracker_kwargs.pop("model", "imm")
        if model != "imm":
            raise ValueError(f"BatchIMMTracker is the IMM tracker only, not model={model!r}")
        n = int(n)
        if n < 1:
            raise ValueError(f"n must be >= 1, not {n}")
        ref = TargetTracker("imm", **tracker_kwargs)  # validates; F, Q, M(dt) and gates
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
        self._P = np.zeros((2, _NS, n))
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
        self._models: dict[float, Model] = {}
        self._work: dict[str, np.ndarray] = {}  # scratch arrays, reused between calls

    @classmethod
    def from_measurement_spec(cls, spec: object, n: int, **kwargs: object,
                              ) -> BatchIMMTracker:
        """Defaults from a mission ``MeasurementSpec`` (``position_sigma_m``,
        ``velocity_sigma_m_s``), as ``TargetTracker.from_measurement_spec``."""
        kwargs.setdefault("position_sigma_m", float(spec.position_sigma_m))
        kwargs.setdefault("velocity_sigma_m_s", float(spec.velocity_sigma_m_s))
        return cls(n, **kwargs)

    # ------------------------------------------------------------------ internals

    def _model(self, dt: float) -> Model:
        """(F1, Q1, M(dt)) of both modes over ``dt``: ``F = kron(F1, I3)`` and
        ``Q = kron(Q1, I3)`` of the scalar tracker's own ``_FQ(dt)`` (checked), and its
        ``mode_transition_for(dt)``."""
        cached = self._models.get(dt)
        if cached is None:
            FQ = self._ref._FQ(dt)
            I3 = np.eye(3)
            F1 = np.stack([F[::3, ::3] for F, _ in FQ])
            Q1 = np.stack([Q[::3, ::3] for _, Q in FQ])
            for (F, Q), f1, q1 in zip(FQ, F1, Q1, strict=True):
                if not (np.array_equal(F, np.kron(f1, I3)) and np.array_equal(Q, np.kron(q1, I3))):
                    raise RuntimeError("F, Q are not kron(., I3)")  # pragma: no cover
            cached = (F1, Q1, self._ref.mode_transition_for(dt))
            if len(self._models) >= _DT_CACHE_MAX:
                self._models.clear()
            self._models[dt] = cached
        return cached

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
        P0 = self._buf("P0", 2, _NS, m)
        x0, cbar = _mix(x, P, mu, model[2], P0, self._buf("tmp", 2, _NS, m),
                        self._buf("DD", _NS, m))
        Pp = self._buf("Pp", 2, _NS, m)
        xp = _propagate(x0, P0, model, Pp)
        if sync:
            _sync_twins(Pp)
        return xp, Pp, cbar

    def _predicted(self, ix: slice | np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Combined (x (9, m), P (54, m), a scratch array) of runs ``ix`` ``dt >= 0``
        ahead, as ``TargetTracker._predicted``."""
        x, P, mu = self._x[..., ix], self._P[..., ix], self._mu[..., ix]
        if dt > 0.0:
            x, P, mu = self._predict(x, P, mu, dt, sync=False)
        m = x.shape[-1]
        Pc = self._buf("Pc", _NS, m)
        return _combine(x, P, mu, Pc, self._buf("DD", _NS, m)), Pc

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
        P = np.zeros((2, _NS, k))
        P[:, _DIAG] = var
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
        m = len(rows)
        x, P, mu = self._x[..., ix], self._P[..., ix], self._mu[..., ix]

        # ---- predict_to(t) where the filter time is earlier
        dt = t - self.t_s[ix]
        lo, hi = float(dt.min()), float(dt.max())
        predicted = hi > 0.0
        if predicted:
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

        # ---- the measurement, runs along the last axis
        pz = p[ix].T  # (3, m)
        rpz = rp if rp.shape[1] == 1 else rp[:, ix]  # (3, m) or (3, 1)
        if v is None:
            z, r = pz, rpz
        else:
            z = np.concatenate([pz, v[ix].T])
            r = np.concatenate(np.broadcast_arrays(rpz, self._rv_default))
        dz = len(z)
        mi = _MEAS[dz]

        # ---- S = H P H^T + R of the combined prior (0) and of each mode (1, 2)
        S = self._buf(f"S{dz}", 4, dz * dz, m)  # 3: D_z D_z^T, D = x_0 - x_1
        np.take(P, mi.S, axis=1, out=S[1:3], mode="clip")
        D = x[0] - x[1]
        np.multiply(D[:dz, None], D[None, :dz], out=S[3].reshape(dz, dz, m))
        np.einsum("km,kem->em", np.concatenate([mu, (mu[0] * mu[1])[None]]), S[1:],
                  out=S[0])
        S = S[:3]
        S[:, mi.diag] += r
        Si, det = _inv3(S, True, self._buf, "3") if dz == 3 else _inv6(S, self._buf)
        # the gate: NIS = y^T S^-1 y on the combined prior
        xc = np.einsum("jm,jkm->km", mu, x)
        yc = z - xc[:dz]
        nis = np.einsum("abm,am,bm->m", Si[0].reshape(dz, dz, m), yc, yc)
        divert = ~(np.minimum(nis, det[0]) >= 0.0)  # NaN, or S not positive definite
        gate = self._gates.get(dz)
        gated = divert.copy() if gate is None else (nis > gate) | divert
        faded: np.ndarray | None = None
        trR = rpz[0] + rpz[1] + rpz[2]
        if gated.any():
            gated &= ~divert
            if gated.any():
                lam = self._refuse(ix, rows, gated, divert, t, pz, trR, z, r, xc, D, P, mu,
                                   S, yc, gate)
                faded = lam > 1.0
                if faded.any():  # a manoeuvre: both modes' priors inflated by lambda
                    P[..., faded] *= lam[faded]
                    np.take(P, mi.S, axis=1, out=S[1:3], mode="clip")
                    S[1:3, mi.diag] += r
                    Si, det = (_inv3(S, True, self._buf, "3") if dz == 3
                               else _inv6(S, self._buf))
            upd = ~(gated | divert)
        else:
            upd = None  # every run
        if faded is None or not faded.any():
            faded = None
        self._last_t[ix] = t  # _last_z = (t, p, tr R_p)
        self._last_p[:, ix] = pz
        self._last_trR[ix] = trR

        # ---- update of both modes (computed for every run, kept where inside the gate)
        Pn = self._buf("Pn", 2, _NS, m)
        nr = 9 - dz
        xn, mun, ok = _kalman(x, P, mu, z, r, Si[1:], det[1:], mi, Pn,
                              self._buf(f"rhs{dz}", 2, dz, nr + 1, m),
                              self._buf(f"W{dz}", 2, dz, nr + 1, m),
                              self._buf(f"Frr{dz}", 2, nr, nr, m))
        if not ok.all():
            divert |= ~ok
            upd = ok if upd is None else upd & ok
        if upd is None:  # the usual case: every run updated
            if every:
                self._x, self._mu = xn, mun
                self._adopt("Pn", Pn)
            else:
                self._x[..., ix], self._P[..., ix], self._mu[..., ix] = xn, Pn, mun
            urows: slice | np.ndarray = ix
            accepted[ix] = True
        else:
            if predicted:  # runs refused stay predicted to t
                x[..., upd], P[..., upd], mu[..., upd] = xn[..., upd], Pn[..., upd], mun[..., upd]
                if every:
                    self._x, self._mu = x, mu
                    self._adopt("Pp", P)
                else:
                    self._x[..., ix], self._P[..., ix], self._mu[..., ix] = x, P, mu
            else:
                k = rows[upd]
                self._x[..., k], self._P[..., k], self._mu[..., k] = (
                    xn[..., upd], Pn[..., upd], mun[..., upd])
            urows = rows[upd]
            accepted[urows] = True
            self.diverted[rows[divert]] = True
        self._n_gated_run[urows] = 0
        self._t_last_update[urows] = t
        self.counters["updates"][urows] += 1
        if faded is not None:  # fused with a fading factor: in a manoeuvre
            frows = rows[faded & upd]
            self._quiet_run[frows] = 0
            self._in_manoeuvre[frows] = True
            self.counters["faded"][frows] += 1
            urows = rows[upd & ~faded]
        self._coherent_run[urows] = 0
        self._quiet_run[urows] += 1  # inside the gate: calm again after manoeuvre_run
        self._in_manoeuvre[urows] &= self._quiet_run[urows] < (self._manoeuvre_run or 1)

    def _refuse(self, ix: slice | np.ndarray, rows: np.ndarray, gated: np.ndarray,
                divert: np.ndarray, t: float, pz: np.ndarray, trR: np.ndarray,
                z: np.ndarray, r: np.ndarray, xc: np.ndarray, D: np.ndarray, P: np.ndarray,
                mu: np.ndarray, S: np.ndarray, yc: np.ndarray, gate: float) -> None:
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
        trPv = (mu[0] * P[0, _DIAG[3:6]] + mu[1] * P[1, _DIAG[3:6]]
                + (mu[0] * mu[1]) * (Dv * Dv)).sum(axis=0)
        allowed = (3.0 * np.sqrt(self._last_trR[ix] + trR)
                   + (2.0 * speed + 3.0 * np.sqrt(np.maximum(trPv, 0.0)) + 1.0) * dt_z)
        dp = pz - self._last_p[:, ix]
        coherent = np.sqrt((dp * dp).sum(axis=0)) <= allowed

        n_gated = self._n_gated_run[ix]
        c_run = self._coherent_run[ix]
        chained = coherent & ((c_run > 0) | (n_gated == 0))
        c_run = np.where(gated, np.where(chained, c_run + 1, 0), c_run)
        self._coherent_run[ix] = c_run
        lam = np.ones(len(rows))
        if self._manoeuvre_run is not None:  # _manoeuvring(coherent)
            in_m = self._in_manoeuvre[ix]
            for b in np.flatnonzero(gated & chained
                                    & (in_m | (c_run >= self._manoeuvre_run))):
                R = np.diag(np.broadcast_to(r, (dz, len(rows)))[:, b])
                A = S[0, :, b].reshape(dz, dz) - R  # H P H^T of the combined prior
                fade = _fading_factor(A, R, yc[:, b], gate)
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
        if rows is None:
            ix: slice | np.ndarray = slice(None)
            m = self.n
        else:
            ix = np.asarray(rows)
            ix = np.flatnonzero(ix) if ix.dtype == bool else ix.astype(np.intp, copy=False)
            m = len(ix)
        valid = (self.initialised & ~self.diverted)[ix]
        dt = np.maximum(t - self.t_s[ix], 0.0)  # NaN where not initialised
        if m and valid.all() and dt.min() == dt.max():
            x, Pc = self._predicted(ix, float(dt[0]))
            P = Pc[_FULL]
        else:
            x = np.full((9, m), np.nan)
            P = np.full((81, m), np.nan)
            vrows = np.flatnonzero(valid)
            for g in np.unique(dt[vrows]):
                sel = vrows[dt[vrows] == g]
                x[:, sel], Pc = self._predicted(sel if rows is None else ix[sel], float(g))
                P[:, sel] = Pc[_FULL]
        x = x.T
        return x[:, 0:3], x[:, 3:6], x[:, 6:9], P.T.reshape(m, 9, 9)
