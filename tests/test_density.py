"""The shortlist scaled by each place's neighbourhood (evaluation.density)."""

from __future__ import annotations

import numpy as np
import pytest

from radar2lidar.evaluation.density import EXCLUDED_M, place_scales, rescaled_shortlist
from radar2lidar.evaluation.retrieval import Retrieval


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
