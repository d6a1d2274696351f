"""The shortlist scaled by each place's neighbourhood (evaluation.density)."""

from __future__ import annotations

import numpy as np
import pytest

from radar2lidar.config import EvaluationConfig
from radar2lidar.evaluation.density import (
    EXCLUDED_M,
    place_scales,
    rescaled_shortlist,
    signature_shortlist,
)
from radar2lidar.evaluation.knn import knn
from radar2lidar.evaluation.retrieval import Retrieval

SCALED = EvaluationConfig(density_neighbours=10, density_exponent=0.5, density_pool=500)


def brute_scales(sig: np.ndarray, xy: np.ndarray, k: int) -> np.ndarray:
    out = []
    for i in range(len(sig)):
        far = np.linalg.norm(xy - xy[i], axis=1) > EXCLUDED_M
        d = np.sort(np.linalg.norm(sig[far] - sig[i], axis=1))[:k]
        out.append(d.mean() if len(d) else np.nan)
    out = np.array(out)
    out[np.isnan(out)] = np.nanmedian(out)
    return out


def test_scales_match_a_brute_force_that_skips_each_places_own_street():
    rng = np.random.default_rng(0)
    sig = rng.normal(size=(300, 16)).astype(np.float32)
    xy = rng.uniform(0, 400, size=(300, 2))
    xy[:5] = [2000.0, 2000.0]  # five frames of one far street: four others within, so skipped
    xy[5] = [5000.0, 5000.0]
    got = place_scales(np.c_[sig], np.c_[xy, np.zeros(300)], 7)
    np.testing.assert_allclose(got, brute_scales(sig, xy, 7), rtol=1e-4)


def test_a_place_with_no_other_place_far_enough_gets_the_median():
    sig = np.arange(12, dtype=np.float32).reshape(4, 3)
    xy = np.array([[0, 0], [10, 0], [20, 0], [1000, 0]], float)
    got = place_scales(sig, xy, 2)
    assert got[3] == pytest.approx(np.linalg.norm(sig[:3] - sig[3], axis=1)[1:].mean())
    assert got[0] == pytest.approx(np.linalg.norm(sig[0] - sig[3]))
    assert np.isfinite(got).all()


def test_a_hub_near_everything_loses_its_place_in_the_shortlist():
    """In many dimensions the place at the cloud's centre is nearer every other than they are to
    each other. A query pulled toward the centre (off the distribution) is nearest that hub
    before scaling and nearest its own place after."""
    rng = np.random.default_rng(1)
    sig = np.r_[np.zeros((1, 64)), rng.normal(size=(200, 64))].astype(np.float32)  # row 0: hub
    xy = np.c_[np.arange(201) * 1000.0, np.zeros(201)]
    query = 0.48 * sig[1]
    d = np.linalg.norm(sig - query, axis=1)
    order = np.argsort(d)[None]
    first = Retrieval(order, d[order].astype(np.float32))
    assert first.ranking[0, 0] == 0
    scaled = rescaled_shortlist(first, place_scales(sig, xy, 10), 0.5, 201)
    assert scaled.ranking[0, 0] == 1
    assert sorted(scaled.ranking[0]) == list(range(201))


def test_only_the_pool_is_reordered_and_the_tail_keeps_its_order():
    ranking = np.array([[4, 3, 2, 1, 0]])
    first = Retrieval(ranking, np.array([[1.0, 2.0, 3.0, 4.0, 5.0]], np.float32))
    scales = np.array([1.0, 1.0, 100.0, 1.0, 1.0], np.float32)
    got = rescaled_shortlist(first, scales, 1.0, 3)
    assert got.ranking.tolist() == [[2, 4, 3, 1, 0]]
    np.testing.assert_allclose(got.distances[0, :3], [0.03, 1.0, 2.0], rtol=1e-6)
    assert np.isinf(got.distances[0, 3:]).all()


def clustered(dim: int):
    """3,000 signatures in 60 clusters whose spread lies mostly in 16 axes (as low-frequency
    FFT magnitudes' does), 20 queries near places, and scales over two orders of magnitude."""
    rng = np.random.default_rng(2)
    centres = np.zeros((60, dim))
    centres[:, :16] = rng.normal(size=(60, 16)) * 4
    spread = np.r_[np.ones(16), np.full(dim - 16, 0.2)]
    sig = centres[rng.integers(0, 60, 3000)] + rng.normal(size=(3000, dim)) * spread
    queries = sig[rng.choice(3000, 20, replace=False)] + 0.3 * rng.normal(size=(20, dim)) * spread
    scales = np.exp(rng.uniform(-2.3, 2.3, 3000)).astype(np.float32)
    return sig.astype(np.float32), queries.astype(np.float32), scales


def exact_pool(sig, queries, scales) -> Retrieval:
    d, i = knn(sig, queries, SCALED.density_pool, index="flat")
    return rescaled_shortlist(Retrieval(i, d), scales, 0.5, SCALED.density_pool)


def test_with_exact_search_the_pool_is_measured_exactly_and_rescaled():
    """Up to FLAT_MAX_PLACES places the pool is the exact nearest `density_pool`, re-ordered:
    the setting as its rule measured it."""
    sig, queries, scales = clustered(32)
    got, want = signature_shortlist(sig, queries, 100, SCALED, scales), exact_pool(*clustered(32))
    assert np.array_equal(got.ranking, want.ranking)
    assert np.array_equal(got.distances, want.distances)


def test_an_index_that_keeps_every_dimension_measures_its_whole_pool(monkeypatch):
    import radar2lidar.evaluation.ann as ann

    sig, queries, scales = clustered(32)  # the plan projects on 128 axes: none dropped here
    monkeypatch.setattr(ann, "FLAT_MAX_PLACES", 100)
    got = signature_shortlist(sig, queries, 100, SCALED, scales)
    d, i = knn(sig, queries, SCALED.density_pool)  # the index's pool, measured in full
    want = rescaled_shortlist(Retrieval(i, d), scales, 0.5, SCALED.density_pool)
    assert np.array_equal(got.ranking, want.ranking)
    assert np.array_equal(got.distances, want.distances)


def test_a_projecting_index_orders_its_pool_in_its_axes_and_measures_its_shortlist(monkeypatch):
    """Above FLAT_MAX_PLACES, with an index that drops axes: the index's pool, ordered by the
    distances in its axes over scale**a, and its first `shortlist` by the full ones; nearly
    the exact pool's order where the dropped axes hold little."""
    import radar2lidar.evaluation.ann as ann
    from radar2lidar.evaluation.knn import auto_index, auto_projections

    sig, queries, scales = clustered(160)
    monkeypatch.setattr(ann, "FLAT_MAX_PLACES", 100)
    plan = ann.plan_index(len(sig), sig.shape[1])
    got = signature_shortlist(sig, queries, 100, SCALED, scales)
    m = plan.shortlist
    assert got.ranking.shape == (20, SCALED.density_pool)
    head = got.ranking[:, :m]
    full = np.linalg.norm(sig[head] - queries[:, None], axis=2) / np.sqrt(scales[head])
    np.testing.assert_allclose(got.distances[:, :m], full, rtol=1e-4)
    assert (np.diff(got.distances[:, :m], axis=1) >= 0).all()
    assert np.isinf(got.distances[:, m:]).all()
    axes, rows, _ = auto_projections(sig, plan)
    assert rows.shape == (len(sig), plan.pca)
    near = np.linalg.norm(rows[got.ranking] - axes.apply(queries)[:, None], axis=2)
    near /= np.sqrt(scales[got.ranking])
    assert (np.diff(near[:, m:], axis=1) >= -1e-4).all()  # the tail: the axes' scaled order
    assert (near[:, :m].max(1) <= near[:, m:].min(1) + 1e-4).all()  # measured: its first m
    pool = ann.index_candidates(auto_index(sig, plan)[0], plan, queries, SCALED.density_pool)
    for row, want in zip(got.ranking, pool, strict=True):
        assert sorted(row) == sorted(want)  # the index's pool, in another order
    exact = exact_pool(sig, queries, scales)
    assert np.mean(got.ranking[:, :10] == exact.ranking[:, :10]) > 0.9
