import math

import numpy as np

from guidance.frames import M_IL, angles, direction, enu_to_ned, los_angles, ned_to_enu, wrap_pi


def test_M_IL_is_a_proper_rotation(rng):
    xi = rng.uniform(-math.pi / 2, math.pi / 2, 10_000)
    th = rng.uniform(-math.pi, math.pi, 10_000)
    M = M_IL(xi, th)
    eye = np.einsum("nij,nkj->nik", M, M)
    assert np.max(np.abs(eye - np.eye(3))) < 1e-14
    assert np.allclose(np.linalg.det(M), 1.0, atol=1e-14)
    assert np.allclose(np.cross(M[:, 0], M[:, 1]), M[:, 2], atol=1e-14)
    # first row is the LOS direction: M maps the LOS onto +x of the LOS frame
    assert np.allclose(M[:, 0], direction(xi, th))
    r = direction(xi, th) * rng.uniform(1, 100, (10_000, 1))
    assert np.allclose(np.einsum("nij,nj->ni", M, r)[:, 1:], 0.0, atol=1e-12)


def test_enu_ned_round_trip_and_meaning(rng):
    v = rng.normal(size=(100, 3))
    assert np.allclose(ned_to_enu(enu_to_ned(v)), v)
    assert np.allclose(enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])  # east, north, up


def test_angles_invert_direction(rng):
    a = rng.uniform(-1.5, 1.5, 1000)
    b = rng.uniform(-3.1, 3.1, 1000)
    a2, b2 = angles(direction(a, b) * 7.0)
    assert np.allclose(a, a2) and np.allclose(b, b2)
    xi, _ = los_angles(np.array([0.0, 0.0, 5.0]))
    assert math.isclose(float(xi), math.pi / 2)


def test_wrap_onto_half_open_interval():
    assert float(wrap_pi(math.pi)) == math.pi
    assert float(wrap_pi(-math.pi)) == math.pi
    assert math.isclose(float(wrap_pi(3 * math.pi / 2)), -math.pi / 2)
    assert math.isclose(float(wrap_pi(-7.0)), -7.0 + 2 * math.pi)


def test_geodetic_round_trip_and_direction(rng):
    from guidance.geodesy import GeodeticOrigin

    o = GeodeticOrigin(47.397742, 8.545594, 488.0)
    for _ in range(50):
        p = rng.uniform(-2000, 2000, 3)
        assert np.allclose(o.geodetic_to_ned(*o.ned_to_geodetic(p)), p, atol=1e-6)
    lat, lon, alt = o.ned_to_geodetic(np.array([100.0, 0.0, -30.0]))
    assert lat > o.lat_deg and abs(lon - o.lon_deg) < 1e-9 and abs(alt - 518.0) < 0.01
