"""Scan Context: the all-shifts FFT form equals the original per-shift loop; retrieval works."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from radar2lidar.baselines.scan_context import (
    candidate_count,
    ring_key,
    sc_distance_candidates,
    sc_distance_matrix,
    sc_distance_naive,
    sc_distance_pairs,
    sc_distance_topk,
    scan_context_retrieve,
)


def sparse_sc(rng, n, rings=40, sectors=120, empty=0.3):
    """Scan contexts with whole empty columns, as real ones have."""
    x = rng.random((n, rings, sectors)).astype(np.float32)
    x *= rng.random((n, 1, sectors)) > empty
    x *= rng.random((n, rings, sectors)) > 0.5
    return x


def test_matrix_equals_naive_loop():
    rng = np.random.default_rng(0)
    a, b = sparse_sc(rng, 6), sparse_sc(rng, 7)
    b[0] = 0.0  # an empty scan: no shared columns at any shift -> similarity 0
    b[1] = np.roll(a[2], 17, axis=1)
    fast = sc_distance_matrix(a, b, budget_bytes=1e5)  # forces several chunks
    slow = np.array([[sc_distance_naive(x, y)[0] for y in b] for x in a])
    np.testing.assert_allclose(fast, slow, atol=1e-5)
    assert fast[:, 0] == pytest.approx(1.0)
    assert fast[2, 1] == pytest.approx(0.0, abs=1e-5)


def test_pairs_recover_the_shift():
    rng = np.random.default_rng(1)
    a = sparse_sc(rng, 5)
    shifts = np.array([0, 1, 30, 119, 64])
    b = np.stack([np.roll(x, s, axis=1) for x, s in zip(a, shifts, strict=True)])
    dist, shift = sc_distance_pairs(a, b)
    np.testing.assert_allclose(dist, 0.0, atol=1e-5)
    np.testing.assert_array_equal(shift, shifts)
    for x, y, s in zip(a, b, shift, strict=True):
        assert sc_distance_naive(x, y)[1] == s


@settings(max_examples=25, deadline=None)
@given(
    rings=st.integers(1, 6),
    sectors=st.integers(1, 13),
    seed=st.integers(0, 2**16),
    empty=st.floats(0.0, 0.9),
)
def test_pairs_equal_naive_any_shape(rings, sectors, seed, empty):
    rng = np.random.default_rng(seed)
    a, b = sparse_sc(rng, 3, rings, sectors, empty), sparse_sc(rng, 3, rings, sectors, empty)
    dist, _ = sc_distance_pairs(a, b)
    slow = [sc_distance_naive(x, y)[0] for x, y in zip(a, b, strict=True)]
    np.testing.assert_allclose(dist, slow, atol=1e-5)


def test_topk_equals_sorted_matrix():
    rng = np.random.default_rng(2)
    a, b = sparse_sc(rng, 9), sparse_sc(rng, 20)
    full = sc_distance_matrix(a, b)
    d, i = sc_distance_topk(a, b, 4, budget_bytes=2e5)
    np.testing.assert_allclose(d, np.sort(full, axis=1)[:, :4], atol=1e-6)
    np.testing.assert_allclose(np.take_along_axis(full, i, 1), d, atol=1e-6)


def test_ring_key_ignores_rotation():
    rng = np.random.default_rng(3)
    a = sparse_sc(rng, 2)
    np.testing.assert_allclose(ring_key(a), ring_key(np.roll(a, 40, axis=2)), atol=1e-6)
    assert ring_key(a).shape == (2, 40)


def test_candidate_count_is_one_percent_at_least_one():
    assert candidate_count(50, 0.01) == 1
    assert candidate_count(1000, 0.01) == 10
    assert candidate_count(3, 1.0) == 3


def test_retrieval_finds_rotated_copies():
    rng = np.random.default_rng(4)
    db = sparse_sc(rng, 50)
    perm = rng.permutation(50)[:10]
    q = np.stack([np.roll(db[j], rng.integers(120), axis=1) for j in perm])
    r = scan_context_retrieve(q, db, candidate_fraction=0.1)
    assert r.candidates.shape == (10, 5)
    np.testing.assert_array_equal(r.top1, perm)
    assert np.all(np.diff(r.distances, axis=1) >= 0)


def test_rejects_wrong_shapes():
    with pytest.raises(ValueError, match="rings, sectors"):
        sc_distance_matrix(np.zeros((3, 4)), np.zeros((3, 4, 5)))
    with pytest.raises(ValueError, match="differ"):
        sc_distance_pairs(np.zeros((2, 4, 5)), np.zeros((3, 4, 5)))


def test_candidates_equal_matrix_entries():
    rng = np.random.default_rng(5)
    q, db = sparse_sc(rng, 12), sparse_sc(rng, 30)
    cand = rng.integers(0, 30, size=(12, 4))
    d, s = sc_distance_candidates(q, db, cand, budget_bytes=1e5)
    np.testing.assert_allclose(d, np.take_along_axis(sc_distance_matrix(q, db), cand, 1), atol=1e-6)
    assert s.shape == (12, 4) and s.min() >= 0 and s.max() < 120


@pytest.fixture
def real_radar_sc(oxford_partial):
    """The 11 real Oxford scans (about 2 m apart) as radar scan contexts."""
    from radar2lidar.config import RepresentationConfig
    from radar2lidar.datasets.factory import open_sequence
    from radar2lidar.preprocessing.polar_images import radar_scan_context

    seq = open_sequence(oxford_partial)
    cfg = RepresentationConfig()
    return np.stack([radar_scan_context(seq.radar(i), cfg) for i in range(len(seq.timestamps))])


def test_real_radar_scans(real_radar_sc):
    sc = real_radar_sc
    d = sc_distance_matrix(sc, sc)
    np.testing.assert_allclose(d[2, 5], sc_distance_naive(sc[2], sc[5])[0], atol=1e-5)
    np.testing.assert_allclose(np.diag(d), 0.0, atol=1e-5)
    off = d + np.eye(len(sc)) * 9
    assert np.all(np.abs(np.argmin(off, axis=1) - np.arange(len(sc))) == 1)  # a neighbour
    assert d[0, 1] < d[0, 5] < d[0, 10]  # farther apart, less alike
    rotated = np.roll(sc[4], 37, axis=1)  # the vehicle turned by 37 sectors (111 degrees)
    dist, shift = sc_distance_pairs(sc[4:5], rotated[None])
    assert dist[0] == pytest.approx(0.0, abs=1e-5) and shift[0] == 37
