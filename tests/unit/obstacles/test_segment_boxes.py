"""obstacles/segment_boxes.py: exact segment-box distances over pairs, the bulk query
of the guard's prefilter, and the region query, against brute force."""

from __future__ import annotations

import numpy as np
import pytest

from obstacles.brute_force import segment_box_distance_sq
from obstacles.segment_boxes import BoxSet, pair_distance_sq, segments_boxes_min_distance_sq


def _random_pairs(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    """Segments and boxes in the same few metres, with the degenerate cases mixed in:
    zero-length segments, axis-parallel segments (zero components), ends on a face,
    segments inside a box, flat boxes."""
    p0 = rng.uniform(-6, 6, (n, 3))
    p1 = p0 + rng.normal(0, 5, (n, 3))
    lo = rng.uniform(-4, 3, (n, 3))
    hi = lo + rng.uniform(0.0, 4, (n, 3))
    k = n // 8
    p1[:k] = p0[:k]  # zero length
    p1[k:2 * k, 1:] = p0[k:2 * k, 1:]  # along x only
    p1[2 * k:3 * k, 2] = p0[2 * k:3 * k, 2]  # horizontal
    p0[3 * k:4 * k, 0] = lo[3 * k:4 * k, 0]  # starts on a face plane
    p0[4 * k:5 * k] = 0.5 * (lo[4 * k:5 * k] + hi[4 * k:5 * k])  # starts inside
    hi[5 * k:6 * k, 2] = lo[5 * k:6 * k, 2]  # flat box
    return p0, p1, lo, hi


def test_pair_distance_matches_brute_force_on_thousands_of_pairs():
    rng = np.random.default_rng(15)
    p0, p1, lo, hi = _random_pairs(rng, 4000)
    got = pair_distance_sq(p0, p1, lo, hi)
    boxes = np.stack([lo, hi], 1)
    ref = np.array([segment_box_distance_sq(p0[k], p1[k], boxes[k:k + 1])[0]
                    for k in range(len(p0))])
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)
    assert np.count_nonzero(ref == 0.0) > 300 and np.count_nonzero(ref > 1.0) > 1000


def test_pair_distance_is_the_minimum_over_a_dense_sampling():
    """Sampled points give upper bounds; the true minimum is within the sampling step
    times |d| of the best sample (the distance is 1-Lipschitz in the point)."""
    rng = np.random.default_rng(16)
    p0, p1, lo, hi = _random_pairs(rng, 1500)
    got = pair_distance_sq(p0, p1, lo, hi)
    t = np.linspace(0.0, 1.0, 4001)
    x = p0[:, None, :] + t[None, :, None] * (p1 - p0)[:, None, :]
    g = np.maximum(np.maximum(lo[:, None, :] - x, 0.0), x - hi[:, None, :])
    sampled = np.sqrt(np.min(np.sum(g * g, axis=2), axis=1))
    exact = np.sqrt(got)
    step = np.linalg.norm(p1 - p0, axis=1) / (len(t) - 1)
    assert np.all(exact <= sampled + 1e-9)  # never above a point of the segment
    assert np.all(sampled - exact <= 0.5 * step + 1e-9)  # and not below the true minimum


def test_pair_distance_on_hand_checked_cases():
    lo = np.array([[0.0, 0.0, 0.0]] * 4)
    hi = np.array([[1.0, 1.0, 1.0]] * 4)
    p0 = np.array([[-1.0, 0.5, 0.5], [2.0, 2.0, 0.5], [3.0, -1.0, 0.5], [0.5, 0.5, 3.0]])
    p1 = np.array([[2.0, 0.5, 0.5], [2.0, 2.0, 0.5], [3.0, 5.0, 0.5], [0.5, 0.5, 3.0]])
    # through the box; a point off a vertical edge; a segment parallel to a face; a point
    np.testing.assert_allclose(pair_distance_sq(p0, p1, lo, hi), [0.0, 2.0, 4.0, 4.0],
                               atol=1e-12)
    assert len(pair_distance_sq(np.zeros((0, 3)), np.zeros((0, 3)), lo[:0], hi[:0])) == 0


def test_min_distance_is_exact_within_reach_and_beyond_it_otherwise():
    rng = np.random.default_rng(17)
    for _ in range(40):
        K, N = int(rng.integers(1, 30)), int(rng.integers(1, 40))
        p0 = rng.uniform(-10, 10, (K, 3))
        p1 = p0 + rng.normal(0, 8, (K, 3))
        p1[::4, 2] = p0[::4, 2]
        lo = rng.uniform(-10, 10, (N, 3))
        hi = lo + rng.uniform(0.1, 6, (N, 3))
        reach = rng.uniform(0.0, 4.0, K)
        got = segments_boxes_min_distance_sq(p0, p1, reach, lo, hi)
        boxes = np.stack([lo, hi], 1)
        ref = np.array([segment_box_distance_sq(p0[k], p1[k], boxes).min() for k in range(K)])
        within = ref <= reach ** 2
        np.testing.assert_allclose(got[within], ref[within], rtol=0, atol=1e-9)
        assert np.all(got[~within] > reach[~within] ** 2)


def _rows(b: np.ndarray) -> list[tuple[float, ...]]:
    return sorted(tuple(r) for r in b.reshape(len(b), 6).tolist())


def test_box_set_region_query_and_cap():
    rng = np.random.default_rng(18)
    lo = rng.uniform(-50, 50, (3000, 3))
    boxes = np.stack([lo, lo + rng.uniform(0.2, 20, (3000, 3))], 1)
    bs = BoxSet(boxes)
    for _ in range(50):
        q_lo = rng.uniform(-60, 40, 3)
        q_hi = q_lo + rng.uniform(0, 30, 3)
        got = bs.near(q_lo, q_hi, cap=10_000)
        assert got is not None
        ref = boxes[np.all((boxes[:, 0] <= q_hi) & (boxes[:, 1] >= q_lo), axis=1)]
        assert _rows(np.stack(got, 1)) == _rows(ref)
    assert bs.near(np.full(3, -100.0), np.full(3, 100.0), cap=100) is None


@pytest.mark.parametrize("n", [0, 1])
def test_box_set_small(n):
    boxes = np.array([[[0.0, 0, 0], [1, 1, 1]]])[:n]
    got = BoxSet(boxes).near(np.zeros(3), np.ones(3), cap=5)
    assert got is not None and len(got[0]) == n
