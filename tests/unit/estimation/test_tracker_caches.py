"""The tracker's cached helpers give exactly what they replace (campaign speed-ups)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import block_diag, logm

from estimation import tracker as tr


def test_block_diag_equals_scipy(rng):
    blocks = [rng.normal(size=(k, k)) for k in (3, 3, 3)]
    assert np.array_equal(tr._block_diag(*blocks), block_diag(*blocks))
    assert np.array_equal(tr._block_diag(blocks[0], blocks[1]), block_diag(blocks[0], blocks[1]))


def test_mode_generator_is_cached_and_still_validates():
    M = np.array([[0.9, 0.1], [0.2, 0.8]])
    G = tr._mode_generator(M, 1.0)
    assert np.array_equal(G, np.real(logm(M)) / 1.0)
    G[0, 0] = 123.0  # callers get a copy: the cache cannot be corrupted
    assert tr._mode_generator(M, 1.0)[0, 0] != 123.0
    with pytest.raises(ValueError):
        tr._mode_generator(np.array([[0.0, 1.0], [1.0, 0.0]]), 1.0)  # no generator
    with pytest.raises(ValueError):
        tr._mode_generator(M, 0.0)


def test_mode_transition_cache_gives_fresh_equal_arrays():
    t = tr.TargetTracker()
    a = t.mode_transition_for(0.05)
    a[0, 0] = -1.0
    b = t.mode_transition_for(0.05)
    assert b[0, 0] != -1.0
    fresh = tr.TargetTracker()  # nothing cached yet
    assert np.array_equal(b, fresh.mode_transition_for(0.05))
    assert not np.array_equal(b, t.mode_transition_for(0.5))


def test_diagonal_covariance_check():
    assert np.array_equal(tr._as_cov3([1.0, 2.0, 3.0], "R"), np.diag([1.0, 2.0, 3.0]))
    for bad in ([1.0, 0.0, 1.0], [1.0, -2.0, 1.0], [1.0, np.nan, 1.0]):
        with pytest.raises(tr._Invalid):
            tr._as_cov3(bad, "R")
    with pytest.raises(tr._Invalid):
        tr._as_cov3(np.array([[1.0, 2.0, 0], [2.0, 1.0, 0], [0, 0, 1.0]]), "R")  # indefinite
