"""The engagement scorer (companion.navigation.scoring): its definitions on hand-made
tracks, and its batch twin EngagementScoreBatch row by row against EngagementScore."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.navigation.scoring import EngagementScore, EngagementScoreBatch
from guidance.intercept import step_approach


def test_a_capture_within_the_step_ends_the_simulated_track_at_the_capture_point():
    score = EngagementScore(capture_radius_m=1.0)
    p0, p1 = np.zeros(3), np.array([10.0, 0.0, 0.0])
    target = np.array([5.0, 0.0, 0.0])  # still: the range falls to 1 m at x = 4
    score.begin(p0, target - p0, capture_time_s=0.0)
    scored = score.advance(2.0, 1.0, p0, p1, target - p0, target - p1)
    assert score.intercepted and scored.capture_s == pytest.approx(0.4)
    assert score.time_s == pytest.approx(2.4)
    np.testing.assert_allclose(score.intercept_point_m, [4.0, 0.0, 0.0])
    assert score.path_length_m == pytest.approx(4.0)
    assert score.miss_distance_m == 0.0  # the closest approach of the step


def test_the_measured_track_runs_to_the_sample_after_the_capture():
    score = EngagementScore(capture_radius_m=1.0)
    p0, p1 = np.zeros(3), np.array([10.0, 0.0, 0.0])
    target = np.array([5.0, 0.0, 0.0])
    score.begin(p0, target - p0)
    scored = score.advance(0.0, 1.0, p0, p1, target - p0, target - p1,
                           track_ends_at_capture=False)
    assert scored.capture_s == pytest.approx(0.4)
    np.testing.assert_array_equal(score.intercept_point_m, p1)
    assert score.path_length_m == pytest.approx(10.0)


def test_a_start_inside_the_radius_counts_only_when_the_start_is_known():
    near = np.array([0.5, 0.0, 0.0])
    known = EngagementScore(capture_radius_m=1.0)
    known.begin(np.zeros(3), near, capture_time_s=0.0)
    assert known.intercepted and known.time_s == 0.0
    measured = EngagementScore(capture_radius_m=1.0)
    measured.begin(np.zeros(3), near)
    assert not measured.intercepted and measured.miss_distance_m == 0.5


def test_a_step_of_no_duration_scores_the_range_at_its_end():
    score = EngagementScore(capture_radius_m=1.0)
    score.begin(np.zeros(3), np.array([9.0, 0.0, 0.0]))
    scored = score.advance(1.0, 0.0, np.zeros(3), np.array([3.0, 4.0, 0.0]),
                           np.array([9.0, 0.0, 0.0]), np.array([6.0, 0.0, 0.0]))
    assert scored.capture_s is None and score.miss_distance_m == 6.0
    assert score.path_length_m == 5.0


def test_the_batch_twin_scores_every_row_as_the_scalar_score():
    """EngagementScoreBatch row by row against EngagementScore over random steps
    (captures, near misses, rows that start inside the radius)."""
    rng = np.random.default_rng(7)
    B, R, Ts = 64, 1.5, 0.1
    rel0 = rng.normal(0.0, 4.0, (B, 3))
    rel0[:4] *= 0.05  # starts within the radius
    batch = EngagementScoreBatch.begin(rel0, R)
    scalars = []
    for b in range(B):
        s = EngagementScore(R)
        s.begin(np.zeros(3), rel0[b], capture_time_s=0.0)
        scalars.append(s)
    rel = rel0.copy()
    for k in range(30):
        rows = np.flatnonzero(~batch.intercepted)
        if rows.size == 0:
            break
        rel1 = rel[rows] + rng.normal(0.0, 1.0, (rows.size, 3)) - 0.4 * rel[rows]
        batch.advance(rows, k * Ts, Ts, rel[rows], rel1)
        for i, b in enumerate(rows):
            scalars[b].advance(k * Ts, Ts, np.zeros(3), np.zeros(3), rel[b], rel1[i])
        rel[rows] = rel1
    assert batch.intercepted.sum() > 4  # captures within a step, not only at the start
    for b, s in enumerate(scalars):
        assert bool(batch.intercepted[b]) == s.intercepted
        assert (math.isnan(batch.time_s[b]) if s.time_s is None
                else batch.time_s[b] == pytest.approx(s.time_s, abs=1e-12))
        assert batch.miss_distance_m[b] == pytest.approx(s.miss_distance_m, abs=1e-12)


def test_the_score_uses_the_capture_check_of_the_spec():
    """The step's closest approach is guidance.intercept.step_approach's."""
    r0, r1 = np.array([3.0, -2.0, 0.5]), np.array([-1.0, 2.5, 0.0])
    score = EngagementScore(capture_radius_m=0.1)
    score.begin(np.zeros(3), r0)
    scored = score.advance(0.0, 0.5, np.zeros(3), np.zeros(3), r0, r1)
    assert scored.closest_m == step_approach(r0, r1, 0.5, 0.1).closest_m
