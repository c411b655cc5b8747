"""Batch kernels of :class:`estimation.batch_tracker.BatchIMMTracker`: the IMM steps on a run axis.

Each kernel is one step of the scalar tracker's IMM (:mod:`estimation.imm_filters`)
for ``m`` runs at once, as a few whole-batch numpy operations: the interaction
(:func:`mix`), the prediction (:func:`propagate`), the combined moments
(:func:`combine`) and the update (:func:`kalman`), with closed-form 3x3 and block 6x6
inverses (:func:`inv3`, :func:`inv6`). Arrays: ``x`` (2, 9, m), ``P`` (2, NS, m),
``mu`` (2, m) for mode j = 0 (CV), 1 (CA) of m runs (the runs along the last axis);
each 9x9 covariance is stored as ``NS`` = 54 numbers (the layout below).

The order of operations differs from filterpy's (two-mode identities, closed-form
inverses, the batch folded into products), so results agree with the scalar tracker
to rounding, not bit for bit; they do not depend on how many runs share a call.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable

import numpy as np

from estimation.mode_chain import MODE_PROB_FLOOR

__all__ = [
    "DIAG",
    "FULL",
    "MEASUREMENTS",
    "NS",
    "Buf",
    "MeasurementIndex",
    "Model",
    "combine",
    "innovation",
    "inv3",
    "inv6",
    "kalman",
    "mix",
    "mode_inverses",
    "propagate",
    "sync_twins",
]

_LOG_2PI = math.log(2.0 * math.pi)
_LIKELIHOOD_FLOOR = sys.float_info.min  # filterpy's floor of KalmanFilter.likelihood

# ------------------------------------------------------------------ covariance storage
# A run's 9x9 covariance is 54 numbers along axis -2 (the runs along the last axis):
# entry k = 6 (3 I + J) + q holds P[3 I + alpha, 3 J + beta] for the state types I, J
# (0 = p, 1 = v, 2 = a) and the axis pair q = (alpha, beta), alpha <= beta, diagonal
# pairs first. F = kron(F1, I3) and Q = kron(Q1, I3), so F P F^T + Q maps the 3x3 type
# block M of each axis pair to F1 M F1^T (+ Q1 on the diagonal pairs), products over
# the type axes for the whole batch (propagate). The blocks of the diagonal
# pairs are symmetric and hold their off-diagonal entries twice (twins).
_PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
NS = 9 * len(_PAIRS)
_ROW = np.array([3 * i + _PAIRS[q][0] for i in range(3) for _ in range(3) for q in range(6)])
_COL = np.array([3 * j + _PAIRS[q][1] for _ in range(3) for j in range(3) for q in range(6)])
_STORE = np.empty((9, 9), dtype=np.intp)  # the entry holding P[r, c] (the first twin)
for _k in reversed(range(NS)):
    _STORE[_ROW[_k], _COL[_k]] = _STORE[_COL[_k], _ROW[_k]] = _k
del _k
_TWIN_IJ = np.array([1, 2, 5])  # type blocks 3 I + J with I < J ...
_TWIN_JI = np.array([3, 6, 7])  # ... and 3 J + I: equal on the diagonal pairs q < 3
DIAG = _STORE[np.arange(9), np.arange(9)]
FULL = _STORE.reshape(-1)  # stored -> 9x9 (flat)

# cofactors of a flat 3x3: C_ij = A[i1, j1] A[i2, j2] - A[i1, j2] A[i2, j1] (i1 = i + 1 ...)
_N1, _N2 = (1, 2, 0), (2, 0, 1)
_COF_A = np.array([3 * _N1[i] + _N1[j] for i in range(3) for j in range(3)]
                  + [3 * _N1[i] + _N2[j] for i in range(3) for j in range(3)])
_COF_B = np.array([3 * _N2[i] + _N2[j] for i in range(3) for j in range(3)]
                  + [3 * _N2[i] + _N1[j] for i in range(3) for j in range(3)])
_T9 = np.array([3 * j + i for i in range(3) for j in range(3)])  # flat transpose


class MeasurementIndex:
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


MEASUREMENTS = {dz: MeasurementIndex(dz) for dz in (3, 6)}

Model = tuple[np.ndarray, np.ndarray, np.ndarray]  # F1 (2, 3, 3), Q1 (2, 3, 3), M(dt) (2, 2)
Buf = Callable[..., np.ndarray]  # (name, *shape) -> a scratch array


# ------------------------------------------------------------------ batch kernels
# x (2, 9, m), P (2, 54, m), mu (2, m): mode j = 0 (CV), 1 (CA) of m runs.


def mix(x: np.ndarray, P: np.ndarray, mu: np.ndarray, M: np.ndarray, P0: np.ndarray,
        tmp: np.ndarray, DD: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """IMM interaction: (x0 (2, 9, m), cbar (2, m)); the mixed covariances go to ``P0``
    (2, 54, m) (``tmp`` (2, 54, m), ``DD`` (54, m): scratch).

    ``mu`` floored (the in-place twin of :func:`estimation.mode_chain.floored`),
    ``cbar_j = sum_i mu_i M_ij``, ``omega_ij = M_ij mu_i / cbar_j`` and
    ``x0_j = sum_i omega_ij x_i`` as filterpy; with two modes and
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


def propagate(x0: np.ndarray, P0: np.ndarray, model: Model, Pp: np.ndarray) -> np.ndarray:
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


def sync_twins(P: np.ndarray) -> None:
    """Copy the first twin of each twice-stored entry onto the second, in place."""
    P4 = P.reshape(2, 9, 6, P.shape[-1])
    P4[:, _TWIN_JI, 0:3] = P4[:, _TWIN_IJ, 0:3]


def combine(x: np.ndarray, P: np.ndarray, mu: np.ndarray, Pc: np.ndarray,
            tmp: np.ndarray) -> np.ndarray:
    """filterpy's ``_compute_state_estimate``: the combined x (9, m); the combined P
    goes to ``Pc`` (54, m) (``tmp`` (54, m) scratch): ``sum_j mu_j (P_j + d_j d_j^T)`` as
    ``mu_0 P_0 + mu_1 P_1 + mu_0 mu_1 D D^T`` (``mu_0 + mu_1 = 1``; see :func:`mix`)."""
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


def inv3(A: np.ndarray, symmetric: bool, buf: Buf, tag: str,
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


def inv6(S: np.ndarray, buf: Buf) -> tuple[np.ndarray, np.ndarray]:
    """Inverse (a scratch array) and determinant of a stack (..., 36, m) of flat
    symmetric 6x6, by 3x3 blocks ``[[A, B], [B^T, C]]`` (the Schur complement
    ``C - B^T A^-1 B`` of ``A``)."""
    lead, m = S.shape[:-2], S.shape[-1]
    S6 = S.reshape(*lead, 6, 6, m)
    B, C = S6[..., :3, 3:, :], S6[..., 3:, 3:, :]
    A = buf("6A", *lead, 9, m)
    A.reshape(*lead, 3, 3, m)[...] = S6[..., :3, :3, :]
    Ai, det_a = inv3(A, True, buf, "6a")
    Ai = Ai.reshape(*lead, 3, 3, m)
    AiB = np.einsum("...abm,...bcm->...acm", Ai, B, out=buf("6AiB", *lead, 3, 3, m))
    Sch = np.einsum("...bam,...bcm->...acm", B, AiB, out=buf("6Sch", *lead, 3, 3, m))
    np.subtract(C, Sch, out=Sch)
    Si22, det_s = inv3(Sch.reshape(*lead, 9, m), False, buf, "6s")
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


def kalman(x: np.ndarray, P: np.ndarray, mu: np.ndarray, z: np.ndarray, r: np.ndarray,
           Si: np.ndarray, det: np.ndarray, mi: MeasurementIndex, out: np.ndarray,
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


def innovation(x: np.ndarray, P: np.ndarray, mu: np.ndarray, z: np.ndarray, r: np.ndarray,
               mi: MeasurementIndex, buf: Buf) -> tuple[np.ndarray, ...]:
    """``S = H P H^T + R`` of the combined prior (0) and of each mode (1, 2), their
    inverses and determinants, the combined x, its innovation ``y``, the modes'
    difference ``D = x_0 - x_1`` and the gate's ``NIS = y^T S^-1 y``:
    (S, Si, det, xc, yc, D, nis); ``buf`` gives the scratch arrays."""
    dz, m = mi.dz, x.shape[-1]
    S = buf(f"S{dz}", 4, dz * dz, m)  # 3: D_z D_z^T, D = x_0 - x_1
    np.take(P, mi.S, axis=1, out=S[1:3], mode="clip")
    D = x[0] - x[1]
    np.multiply(D[:dz, None], D[None, :dz], out=S[3].reshape(dz, dz, m))
    np.einsum("km,kem->em", np.concatenate([mu, (mu[0] * mu[1])[None]]), S[1:],
              out=S[0])
    S = S[:3]
    S[:, mi.diag] += r
    Si, det = inv3(S, True, buf, "3") if dz == 3 else inv6(S, buf)
    xc = np.einsum("jm,jkm->km", mu, x)
    yc = z - xc[:dz]
    nis = np.einsum("abm,am,bm->m", Si[0].reshape(dz, dz, m), yc, yc)
    return S, Si, det, xc, yc, D, nis

def mode_inverses(P: np.ndarray, r: np.ndarray, mi: MeasurementIndex, S: np.ndarray,
                  buf: Buf) -> tuple[np.ndarray, np.ndarray]:
    """The modes' ``S`` (rows 1, 2 of ``S``) of the (inflated) priors ``P`` again,
    and the inverses and determinants of all three."""
    np.take(P, mi.S, axis=1, out=S[1:3], mode="clip")
    S[1:3, mi.diag] += r
    return inv3(S, True, buf, "3") if mi.dz == 3 else inv6(S, buf)
