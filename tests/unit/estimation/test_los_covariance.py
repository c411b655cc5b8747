"""LOS-angle covariance (estimation/los_covariance.py; docs/spec/guidance-math.md §9, eqs 39-48).

Monte Carlo samples ``[p_G; p_V]`` from ``C6`` and measures the angles with
``guidance.frames.los_angles`` (atan2), independently of the module's gradients.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimation.los_covariance import (
    VAR_VARTHETA_MAX,
    VAR_XI_MAX,
    G,
    f1,
    f2,
    grad_f1,
    grad_f2,
    grad_vartheta,
    grad_xi,
    joint_covariance,
    los_angles_with_covariance,
    los_covariance,
    los_covariance_from_parts,
    paper_f2,
    paper_grad_f2,
)
from guidance.frames import M_IL, los_angles

N_MC = 100_000
# Example 5: vehicle at the origin, target at (171, 191, 220) m
P_V = np.zeros(3)
P_G = np.array([171.0, 191.0, 220.0])


def _example5_covariances():
    xi, th = los_angles(P_G - P_V)
    M = M_IL(float(xi), float(th))
    # target error in LOS-frame components [e1, e2, e3]: long along the LOS (range),
    # across it elongated between e2 and e3
    S_G = np.array([[9.0, 0.5, 0.3], [0.5, 2.0, 1.4], [0.3, 1.4, 1.6]])
    C_G = M.T @ S_G @ M
    C_V = np.array([[1.0, 0.2, 0.1], [0.2, 1.5, 0.0], [0.1, 0.0, 0.6]])
    # the two estimates share an error source: C_GV = 0.5 L_G L_V^T keeps C6 > 0
    C_GV = 0.5 * np.linalg.cholesky(C_G) @ np.linalg.cholesky(C_V).T
    return C_G, C_V, C_GV


C_G, C_V, C_GV = _example5_covariances()
C6 = joint_covariance(C_G, C_V, C_GV)


def rel_frob(A, B) -> float:
    return float(np.linalg.norm(A - B) / np.linalg.norm(B))


def corr(C) -> float:
    return float(C[0, 1] / math.sqrt(C[0, 0] * C[1, 1]))


def central_gradient(fun, x, eps):
    return np.array([(fun(x + eps * e) - fun(x - eps * e)) / (2 * eps) for e in np.eye(x.size)])


@pytest.fixture(scope="module")
def monte_carlo():
    rng = np.random.default_rng(39_48)
    mean = np.concatenate([P_G, P_V])
    s = mean + rng.standard_normal((N_MC, 6)) @ np.linalg.cholesky(C6).T
    xi, th = los_angles(s[:, :3] - s[:, 3:])
    return np.cov(np.stack([xi, th]))


def _random_ds(rng, n=10):
    d = rng.normal(0.0, 1.0, (n, 3)) * rng.uniform(1.0, 500.0, (n, 1))
    return np.vstack([d, P_G - P_V])


def test_angle_gradients_match_central_differences():
    rng = np.random.default_rng(43)
    worst = 0.0
    for d in _random_ds(rng):
        eps = 1e-5 * np.linalg.norm(d)
        g_xi = central_gradient(lambda x: float(los_angles(x)[0]), d, eps)
        g_th = central_gradient(lambda x: float(los_angles(x)[1]), d, eps)
        worst = max(worst, np.max(np.abs(grad_xi(d) - g_xi)),
                    np.max(np.abs(grad_vartheta(d) - g_th)))
        # G over [p_G; p_V]
        pv = rng.normal(0.0, 10.0, 3)
        x6 = np.concatenate([pv + d, pv])
        G_fd = np.stack([central_gradient(lambda x, i=i: float(los_angles(x[:3] - x[3:])[i]),
                                          x6, eps) for i in (0, 1)])
        worst = max(worst, np.max(np.abs(G(d) - G_fd)))
    assert worst < 1e-7  # measured 1.7e-9 (1.9e-13 at Example 5)
    # batched call equals the rows
    ds = _random_ds(rng)
    assert np.allclose(G(ds), np.stack([G(d) for d in ds]))


def test_tangent_gradients_match_central_differences():
    rng = np.random.default_rng(44)
    worst = 0.0
    for d in _random_ds(rng):
        eps = 1e-6 * np.linalg.norm(d)
        for fun, grad in ((f1, grad_f1), (f2, grad_f2), (paper_f2, paper_grad_f2)):
            g = central_gradient(lambda x, fun=fun: float(fun(x)), d, eps)
            scale = max(1.0, np.max(np.abs(g)))
            worst = max(worst, np.max(np.abs(grad(d) - g)) / scale)
        # the pitch gradient is the tangent gradient through atan: 1/(1 + f1^2)
        assert np.allclose(grad_xi(d), grad_f1(d) / (1.0 + f1(d) ** 2), rtol=1e-12, atol=0)
    assert worst < 1e-7  # measured 5.5e-10 (relative)
    assert grad_f2(P_G)[2] == 0.0 and paper_grad_f2(P_G)[0] == 0.0


def test_C_LOS_matches_monte_carlo_only_with_the_cross_covariance(monte_carlo):
    C_mc = monte_carlo
    C_LOS = los_covariance(P_G, P_V, C6)
    assert C_LOS.shape == (2, 2) and np.allclose(C_LOS, C_LOS.T)
    err = rel_frob(C_LOS, C_mc)
    assert err < 0.02  # measured 0.85 %
    # the same with the cross-covariance dropped
    C_nocross = los_covariance_from_parts(P_G, P_V, C_G, C_V)
    err_nocross = rel_frob(C_nocross, C_mc)
    assert err_nocross > 0.05  # measured 67.7 %
    assert err_nocross == pytest.approx(0.683, abs=0.03)
    # the blocks and the assembled C6 give the same answer
    assert np.allclose(los_covariance_from_parts(P_G, P_V, C_G, C_V, C_GV), C_LOS,
                       rtol=1e-12, atol=0)


def test_xi_vartheta_correlation_matches_monte_carlo(monte_carlo):
    C_mc = monte_carlo
    C_LOS = los_covariance(P_G, P_V, C6)
    assert corr(C_LOS) == pytest.approx(0.448, abs=0.002)
    assert abs(corr(C_LOS) - corr(C_mc)) < 0.02  # Monte Carlo 0.451
    # separate scalar variances (eqs 42, 47) drop it: their 2x2 is diagonal
    assert rel_frob(np.diag(np.diag(C_LOS)), C_mc) > 0.3  # measured 40 %


def test_pose_covariance_5x5_is_accepted_for_C_G():
    C_G5 = np.zeros((5, 5))
    C_G5[:3, :3] = C_G
    C_G5[3:, 3:] = np.diag([0.03**2, 0.05**2])
    C_G5[:3, 3] = C_G5[3, :3] = 0.01
    assert np.array_equal(joint_covariance(C_G5, C_V, C_GV), C6)


def test_eq44_corrected_gives_the_yaw_and_the_printed_form_does_not():
    for d, yaw_deg, printed_deg in (
        (np.array([1.0, 1.2, 0.8]) * 7.0, 50.1944, 56.3099),  # the ratio of the brief
        (P_G - P_V, 48.1623, 40.9639),  # Example 5 (docs/spec/guidance-math.md §10)
    ):
        true_yaw = math.degrees(float(los_angles(d)[1]))
        assert true_yaw == pytest.approx(yaw_deg, abs=1e-4)
        assert math.degrees(math.atan(f2(d))) == pytest.approx(true_yaw, abs=1e-12)
        assert math.degrees(math.atan(paper_f2(d))) == pytest.approx(printed_deg, abs=1e-4)
        assert abs(printed_deg - yaw_deg) > 6.0


def test_near_vertical_los_is_finite_and_reports_an_uninformative_yaw():
    for h in (0.0, 1e-12, 1e-9):
        p_G = np.array([h, 0.0, 100.0])
        xi, th, C = los_angles_with_covariance(p_G, P_V, C6)
        assert np.all(np.isfinite(C)) and np.isfinite(xi) and np.isfinite(th)
        assert C[1, 1] == VAR_VARTHETA_MAX and C[0, 1] == 0.0 == C[1, 0]
        # pitch: first-order mean-square deviation from 90 deg, trace(Cov(d)_xy)/rho^2
        Cd = C_G + C_V - C_GV - C_GV.T
        assert C[0, 0] == pytest.approx((Cd[0, 0] + Cd[1, 1]) / 100.0**2, rel=1e-9)
        assert float(xi) == pytest.approx(math.pi / 2, abs=1e-8)
    # just off the vertical the linearised yaw variance (~sigma^2/h^2) is capped
    C = los_covariance(np.array([1e-3, 0.0, 100.0]), P_V, C6)
    assert np.all(np.isfinite(C)) and C[1, 1] == pytest.approx(VAR_VARTHETA_MAX)
    assert np.min(np.linalg.eigvalsh(C)) >= -1e-15
    # coincident points and perfect knowledge are finite too
    assert np.allclose(los_covariance(P_V, P_V, C6), np.diag([VAR_XI_MAX, VAR_VARTHETA_MAX]))
    assert np.allclose(los_covariance(np.array([0.0, 0.0, 5.0]), P_V, np.zeros((6, 6))),
                       np.diag([0.0, VAR_VARTHETA_MAX]))
    # the raw gradient is undefined there, as documented
    assert np.all(np.isnan(grad_vartheta(np.array([0.0, 0.0, 5.0]))[:2]))


def test_capping_keeps_the_correlation_and_batches_mix_cases():
    huge = 1e8 * C6
    C = los_covariance(P_G, P_V, huge)
    C_lin = G(P_G - P_V) @ huge @ G(P_G - P_V).T
    assert C[0, 0] == pytest.approx(VAR_XI_MAX) and C[1, 1] == pytest.approx(VAR_VARTHETA_MAX)
    assert corr(C) == pytest.approx(corr(C_lin), rel=1e-12)
    p_G = np.stack([P_G, np.array([0.0, 0.0, 50.0]), P_V, np.array([3.0, -4.0, 0.0])])
    Cb = los_covariance(p_G, P_V, C6)
    assert Cb.shape == (4, 2, 2) and np.all(np.isfinite(Cb))
    for i in range(4):
        assert np.allclose(Cb[i], los_covariance(p_G[i], P_V, C6))


def test_bad_shapes_are_rejected():
    with pytest.raises(ValueError, match="6, 6"):
        los_covariance(P_G, P_V, np.eye(5))
    with pytest.raises(ValueError, match="C_GV must be 3x3"):
        joint_covariance(C_G, C_V, np.eye(2))
    with pytest.raises(ValueError, match="length 3"):
        grad_xi(np.zeros(2))
