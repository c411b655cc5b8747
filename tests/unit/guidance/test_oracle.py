import math

import numpy as np
import pytest

from companion.sim.offline import simulate
from guidance.frames import direction
from guidance.oracle import oracle_time_continuous, oracle_time_piecewise
from sitl_harness.models.target import TargetTrajectory


def collision_triangle_time(D, V, v, R):
    """|D + V t| = v t + R, smallest t >= 0 (closed form)."""
    a = V @ V - v * v
    b = 2 * (D @ V - v * R)
    c = D @ D - R * R
    disc = b * b - 4 * a * c
    roots = [(-b - math.sqrt(disc)) / (2 * a), (-b + math.sqrt(disc)) / (2 * a)]
    return min(r for r in roots if r >= 0)


def test_piecewise_oracle_equals_collision_triangle(rng):
    for _ in range(200):
        p_V0 = rng.uniform(-100, 100, 3)
        p_G0 = rng.uniform(-500, 500, 3)
        v = rng.uniform(10, 50)
        V = direction(rng.uniform(-1.5, 1.5), rng.uniform(-3, 3)) * v * rng.uniform(0, 0.9)
        Ts = rng.choice([0.05, 0.1, 1.0])
        expected = collision_triangle_time(p_G0 - p_V0, V, v, 0.5)
        n = math.ceil(expected / Ts) + 3
        p_G = p_G0 + np.arange(n + 1)[:, None] * Ts * V
        t = oracle_time_piecewise(p_G, Ts, p_V0, v, 0.5, n * Ts)
        assert t == pytest.approx(expected, abs=1e-9)


def test_continuous_oracle_agrees_with_piecewise_on_manoeuvring_target():
    traj = TargetTrajectory(np.array([141.0, 150, 169]), 6.49, 0.1,
                            mu_fn=lambda k, t: np.pi / 3 - k * np.pi / 60 + (k * np.pi / 120) ** 2,
                            varpi_fn=lambda k, t: -np.pi / 7 + k * np.pi / 110 - k * np.pi / 78)
    p_G = traj.positions(20000)
    p_V0 = np.array([10.0, 47, 28])
    t_pw = oracle_time_piecewise(p_G, 0.1, p_V0, 8.58, 0.5, 1000.0)
    t_ct = oracle_time_continuous(traj.position, p_V0, 8.58, 0.5, 6.49, 1000.0)
    assert t_pw == pytest.approx(28.2715, abs=1e-3)  # docs/spec/guidance-math.md §8
    assert t_ct == pytest.approx(t_pw, abs=1e-9)


def test_oracle_none_when_unreachable():
    p_G = np.array([[100.0, 0, 0]]) + np.arange(101)[:, None] * np.array([[10.0, 0, 0]])
    assert oracle_time_piecewise(p_G, 1.0, np.zeros(3), 5.0, 1.0, 100.0) is None
    assert oracle_time_continuous(lambda t: np.array([100 + 10 * t, 0, 0]), np.zeros(3), 5.0,
                                  1.0, 10.0, 100.0) is None


def test_parallel_navigation_reaches_oracle_against_constant_velocity(mission_factory, rng):
    for _ in range(8):
        m = mission_factory(
            p_V=rng.uniform(-50, 50, 3),
            p_G=rng.uniform(-400, 400, 3) + np.array([0.0, 0.0, 500.0]),
            speed=20.0, v_G=20.0 * rng.uniform(0.2, 0.9),
            target_fpa=float(rng.uniform(-0.5, 0.5)), target_heading=float(rng.uniform(-3, 3)),
            Ts=0.05, R=1.0,
        )
        run = simulate(m, record=False).vehicles[0]
        assert run.intercepted
        assert run.time_s <= 1.005 * run.oracle_time_s
        assert run.time_s >= run.oracle_time_s - 1e-9  # no causal law beats the bound
