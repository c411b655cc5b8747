"""Pose covariance propagation (estimation/pose_covariance.py; docs/spec/guidance-math.md §9, eqs
28-38).

The Monte Carlo "truth" steps each sample along ``guidance.frames.direction`` (eq 2),
independently of the module's own increment, and the comparisons are relative
Frobenius errors of the 5x5 covariance.
"""

from __future__ import annotations

import numpy as np
import pytest

from estimation.pose_covariance import (
    increment,
    jacobians,
    paper_increment,
    paper_jacobian,
    paper_propagate,
    propagate,
)
from guidance.frames import direction

N_MC = 100_000
SIGMA = np.array([0.5, 0.5, 0.3, 0.03, 0.05])  # m, m, m, rad, rad
CORR = np.array([
    [1.0, 0.3, 0.1, 0.2, -0.4],
    [0.3, 1.0, -0.2, 0.3, 0.5],
    [0.1, -0.2, 1.0, 0.4, 0.1],
    [0.2, 0.3, 0.4, 1.0, 0.2],
    [-0.4, 0.5, 0.1, 0.2, 1.0],
])
C0 = CORR * np.outer(SIGMA, SIGMA)
X0 = np.array([10.0, -4.0, 30.0, 0.3, 0.8])  # eta = 0.3 rad, varpi = 0.8 rad
DZ = np.array([5.0, 0.05, -0.1])  # dl, dalpha, dbeta
Q = np.diag([0.1**2, 0.01**2, 0.02**2])


def step_truth(X: np.ndarray, dZ: np.ndarray) -> np.ndarray:
    """Eqs 31 and 33 with eq 2: move ``dl`` along ``d(eta + dalpha, varpi + dbeta)``."""
    eta = X[..., 3] + dZ[..., 1]
    varpi = X[..., 4] + dZ[..., 2]
    p = X[..., :3] + dZ[..., 0, None] * direction(eta, varpi)
    return np.concatenate([p, eta[..., None], varpi[..., None]], axis=-1)


def rel_frob(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.linalg.norm(A - B) / np.linalg.norm(B))


def gaussian(rng, mean, cov, n):
    return mean + rng.standard_normal((n, mean.size)) @ np.linalg.cholesky(cov).T


@pytest.fixture(scope="module")
def one_step():
    rng = np.random.default_rng(28_38)
    Xs = gaussian(rng, X0, C0, N_MC)
    dZs = gaussian(rng, DZ, Q, N_MC)
    return Xs, step_truth(Xs, dZs)


def test_increment_is_a_step_along_the_new_direction():
    rng = np.random.default_rng(32)
    X = np.column_stack([rng.normal(0, 50, (100, 3)), rng.uniform(-1.4, 1.4, 100),
                         rng.uniform(-np.pi, np.pi, 100)])
    dZ = np.column_stack([rng.uniform(0, 10, 100), rng.normal(0, 0.1, (100, 2))])
    assert np.max(np.abs(X + increment(X, dZ) - step_truth(X, dZ))) < 1e-12
    # the printed eq 32 differs only in the z row, by dl (sin varpi' - sin eta')
    diff = paper_increment(X0, DZ) - increment(X0, DZ)
    assert np.allclose(diff[[0, 1, 3, 4]], 0.0)
    assert diff[2] == pytest.approx(5.0 * (np.sin(0.7) - np.sin(0.35)))  # 1.5086 m


def test_J_and_F_match_central_differences():
    rng = np.random.default_rng(36)
    eps = 1e-6
    worst = 0.0
    for _ in range(8):
        X = np.concatenate([rng.normal(0, 100, 3), [rng.uniform(-1.4, 1.4),
                                                     rng.uniform(-np.pi, np.pi)]])
        dZ = np.array([rng.uniform(0.1, 20.0), rng.normal(0, 0.2), rng.normal(0, 0.3)])
        F, J = jacobians(X, dZ)
        J_fd = np.column_stack([(step_truth(X, dZ + eps * e) - step_truth(X, dZ - eps * e))
                                / (2 * eps) for e in np.eye(3)])
        F_fd = np.column_stack([(step_truth(X + eps * e, dZ) - step_truth(X - eps * e, dZ))
                                / (2 * eps) for e in np.eye(5)])
        worst = max(worst, np.max(np.abs(J - J_fd)), np.max(np.abs(F - F_fd)))
        assert F.shape == (5, 5) and J.shape == (5, 3)
        assert np.array_equal(F[0:3, 3:5], J[0:3, 1:3])
        assert np.array_equal(F[:, 0:3], np.eye(5)[:, 0:3])
    assert worst < 1e-6  # measured 8.4e-9
    # the truncated eq 36 J is nowhere near (zero angle columns, old angles)
    J36 = paper_jacobian(X0)
    _, J = jacobians(X0, DZ)
    assert np.max(np.abs(J36 - J)) > 1.0


def test_jacobians_and_propagate_broadcast_over_a_batch():
    rng = np.random.default_rng(5)
    X = X0 + rng.normal(0, 0.1, (4, 5))
    dZ = DZ + rng.normal(0, 0.01, (4, 3))
    F, J = jacobians(X, dZ)
    Xn, Cn = propagate(X, C0, dZ, Q)
    assert F.shape == (4, 5, 5) and J.shape == (4, 5, 3) and Cn.shape == (4, 5, 5)
    for i in range(4):
        Fi, Ji = jacobians(X[i], dZ[i])
        Xi, Ci = propagate(X[i], C0, dZ[i], Q)
        assert np.allclose(F[i], Fi) and np.allclose(J[i], Ji)
        assert np.allclose(Xn[i], Xi) and np.allclose(Cn[i], Ci)


def test_one_step_covariance_matches_monte_carlo(one_step):
    Xs, X1 = one_step
    C_mc = np.cov(X1.T)
    _, C_new = propagate(X0, C0, DZ, Q)
    err = rel_frob(C_new, C_mc)
    noise = rel_frob(np.cov(Xs.T), C0)  # sampling noise of a 1e5-sample covariance
    assert noise < 0.01
    assert err < 0.02  # measured 0.64 % (sampling noise 0.71 %)
    assert np.allclose(C_new, C_new.T) and np.min(np.linalg.eigvalsh(C_new)) > 0.0
    # paper-style baseline (F = I, eq 36 J): C + J36 Q J36^T
    _, C_paper = paper_propagate(X0, C0, DZ, Q)
    err_paper = rel_frob(C_paper, C_mc)
    assert err_paper > 0.05  # measured 43.0 %
    assert err_paper == pytest.approx(0.427, abs=0.02)


def test_twenty_steps_covariance_matches_monte_carlo():
    rng = np.random.default_rng(2020)
    Xs = gaussian(rng, X0, C0, N_MC)
    X, C = X0.copy(), C0.copy()
    Xp, Cp = X0.copy(), C0.copy()
    for _ in range(20):
        Xs = step_truth(Xs, gaussian(rng, DZ, Q, N_MC))
        X, C = propagate(X, C, DZ, Q)
        Xp, Cp = paper_propagate(Xp, Cp, DZ, Q)
    C_mc = np.cov(Xs.T)
    assert rel_frob(C, C_mc) < 0.02  # measured 0.34 %
    assert rel_frob(Cp, C_mc) > 0.5  # measured 98.6 %: without F the angle error never
    # reaches the position
    # the first-order mean drifts by the second-order bias E[cos] < cos E: measured
    # 0.21 m in x after 100 m travelled
    assert np.max(np.abs(X - Xs.mean(axis=0))) < 0.3


def test_corrected_eq32_mean_matches_monte_carlo_and_printed_does_not(one_step):
    _, X1 = one_step
    mean_mc = X1.mean(axis=0)
    X_new, _ = propagate(X0, C0, DZ, Q)
    err = np.max(np.abs(X_new - mean_mc))
    err_printed = np.max(np.abs(X0 + paper_increment(X0, DZ) - mean_mc))
    err_eq37 = np.max(np.abs(paper_propagate(X0, C0, DZ, Q)[0] - mean_mc))
    assert err < 0.02  # measured 0.009 m: second-order bias + sampling noise
    assert err_printed > 1.0  # measured 1.508 m, all of it in z
    assert err_eq37 > 1.0  # measured 1.874 m (old angles as well)
    assert np.argmax(np.abs(X0 + paper_increment(X0, DZ) - mean_mc)) == 2


def test_eq38_as_printed_is_dimensionally_impossible():
    J36 = paper_jacobian(X0)
    term = J36.T @ C0 @ J36  # eq 38's J^T C J
    assert term.shape == (3, 3)
    with pytest.raises(ValueError, match="broadcast"):
        _ = C0 + term


def test_bad_shapes_are_rejected():
    with pytest.raises(ValueError, match="length 5"):
        increment(np.zeros(4), DZ)
    with pytest.raises(ValueError, match="length 3"):
        jacobians(X0, np.zeros(2))
    with pytest.raises(ValueError, match="Q must be"):
        propagate(X0, C0, DZ, np.eye(5))
