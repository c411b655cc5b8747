import numpy as np

from guidance.intercept import step_approach


def test_step_approach_matches_brute_force(rng):
    s = np.linspace(0.0, 1.0, 20001)
    for _ in range(300):
        r0 = rng.normal(size=3) * 5
        r1 = r0 + rng.normal(size=3) * 8
        R = rng.uniform(0.1, 3.0)
        a = step_approach(r0, r1, 1.0, R)
        d = np.linalg.norm(r0[None] + s[:, None] * (r1 - r0)[None], axis=1)
        assert abs(a.closest_m - d.min()) < 1e-3
        inside = np.nonzero(d <= R)[0]
        if inside.size and d[0] > R:
            assert a.capture_s is not None and abs(a.capture_s - s[inside[0]]) < 1e-4
        if not inside.size:
            assert a.capture_s is None


def test_fast_crossing_inside_a_step_is_caught():
    # passes through the capture sphere between the two end points
    a = step_approach(np.array([-50.0, 0.3, 0]), np.array([50.0, 0.3, 0]), 0.1, 0.5)
    assert a.capture_s is not None and abs(a.closest_m - 0.3) < 1e-12
