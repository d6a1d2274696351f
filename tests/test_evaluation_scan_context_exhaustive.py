"""Exhaustive Scan Context retrieval against the naive per-pair, per-shift loop, and the
recall@1-by-distance and true-place-rank figures every evaluation reports."""

from __future__ import annotations

import numpy as np
import pytest

from radar2lidar.baselines.scan_context import sc_distance_naive
from radar2lidar.config import EvaluationConfig
from radar2lidar.evaluation.metrics import true_place_rank
from radar2lidar.evaluation.retrieval import retrieve_scan_context
from radar2lidar.evaluation.scoring import task_metrics


def _scan_contexts(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    sc = rng.integers(0, 255, size=(n, 6, 16)).astype(np.uint8)
    sc[rng.random(sc.shape) < 0.4] = 0  # empty cells, so shared-column counts matter
    return sc


@pytest.mark.parametrize("streamed", [False, True])
def test_exhaustive_ranking_equals_the_naive_loop(streamed: bool):
    db, q = _scan_contexts(30, 0), _scan_contexts(7, 1)
    q[3] = np.roll(db[11], 5, axis=1)  # a rotated copy: distance 0 at shift 5
    cfg = EvaluationConfig(max_n=30, full_matrix_max_pairs=1 if streamed else 10**6, pr_top_k=30)
    r = retrieve_scan_context(q, db, cfg, exhaustive=True)
    naive = np.array([[sc_distance_naive(a, b)[0] for b in db] for a in q])
    order = np.argsort(naive, axis=1, kind="stable")
    np.testing.assert_allclose(r.distances, np.take_along_axis(naive, order, 1), atol=1e-5)
    # equal distances may swap places; each retrieved frame's naive distance must match
    np.testing.assert_allclose(np.take_along_axis(naive, r.ranking, 1), r.distances, atol=1e-5)
    assert r.ranking[3, 0] == 11 and r.distances[3, 0] == pytest.approx(0.0, abs=1e-6)
    if streamed:  # the scores PR uses: minus the naive distance of the frame they name
        assert r.similarity is None and r.top_index.shape == (7, 30)
        naive_top = np.take_along_axis(naive, r.top_index, 1)
        np.testing.assert_allclose(r.top_similarity, -naive_top, atol=1e-5)
    else:
        np.testing.assert_allclose(-r.similarity, naive, atol=1e-5)


@pytest.mark.parametrize("exhaustive", [False, True])
def test_streamed_scores_are_the_full_similarity_s_best(exhaustive: bool):
    """Large evaluations stream PR from each query's top-k pairs: those scores must be the k
    highest of the full similarity, and the full similarity at the frames they name."""
    db, q = _scan_contexts(40, 4), _scan_contexts(9, 5)
    q[2] = np.roll(db[17], 3, axis=1)
    cfg = EvaluationConfig(max_n=5, pr_top_k=12)
    full = retrieve_scan_context(q, db, cfg, exhaustive=exhaustive)
    small = EvaluationConfig(max_n=5, pr_top_k=12, full_matrix_max_pairs=1)
    streamed = retrieve_scan_context(q, db, small, exhaustive=exhaustive)
    assert full.top_similarity is None and streamed.similarity is None
    k = streamed.top_index.shape[1]
    assert 12 <= k < len(db)
    best = -np.sort(-full.similarity, axis=1)[:, :k]
    np.testing.assert_allclose(streamed.top_similarity, best, atol=1e-5)
    at = np.take_along_axis(full.similarity, streamed.top_index, 1)
    np.testing.assert_allclose(at, streamed.top_similarity, atol=1e-5)
    assert streamed.top_index[2, 0] == 17 and streamed.top_similarity[2, 0] == pytest.approx(0)


def test_exhaustive_is_never_worse_than_the_candidate_form():
    db, q = _scan_contexts(200, 2), _scan_contexts(20, 3)
    cfg = EvaluationConfig()
    paper = retrieve_scan_context(q, db, cfg)
    full = retrieve_scan_context(q, db, cfg, exhaustive=True)
    assert np.all(full.distances[:, 0] <= paper.distances[:, 0] + 1e-6)
    assert np.any(full.distances[:, 0] < paper.distances[:, 0] - 1e-6)  # 2 of 200 candidates


def test_true_place_rank_and_recall_by_distance():
    db_poses = np.column_stack([np.arange(10.0) * 4, np.zeros(10), np.zeros(10)])
    q_poses = np.array([[0.5, 0, 0], [20.5, 0, 0], [500.0, 0, 0], [8.2, 0, 0]])
    ranking = np.array([[0, 1, 2], [2, 7, 5], [1, 2, 3], [9, 8, 7]])
    rank = true_place_rank(ranking, q_poses, db_poses, 1.0)
    assert rank[0] == 1 and rank[1] == 3 and np.isnan(rank[2]) and rank[3] == np.inf
    from radar2lidar.evaluation.retrieval import Retrieval

    r = Retrieval(ranking, np.zeros(ranking.shape))
    m = task_metrics(r, q_poses, db_poses, EvaluationConfig(recall_distances=(1.0, 13.0)))
    assert m["recall@1_by_distance"] == {"1": pytest.approx(1 / 4), "13": pytest.approx(2 / 4)}
    assert m["median_true_rank"] == 3  # of 1, 3 and beyond the ranking
    assert m["ranking_length"] == 3
    far = Retrieval(np.array([[9, 8, 7]] * 4), np.zeros((4, 3)))
    assert task_metrics(far, q_poses, db_poses, EvaluationConfig())["median_true_rank"] is None
