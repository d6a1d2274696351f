"""Re-ranking by learned-embedding shift search: exact against a naive loop, recovers rotated
copies, its yaw estimate has the sign of the real polar grid, and Scan Context's weighted term
adds exactly its distance and can overturn the embeddings' order."""

from __future__ import annotations

import numpy as np
import pytest

from radar2lidar.baselines.scan_context import column_spectra, sc_distance_matrix
from radar2lidar.config import EvaluationConfig, RepresentationConfig
from radar2lidar.evaluation.exhaustive_rerank import exhaustive_rerank
from radar2lidar.evaluation.rerank import (
    ScanContextTerm,
    embedding_spectra,
    rerank,
    rerank_distances,
    shift_search,
    shift_to_yaw,
)
from radar2lidar.evaluation.retrieval import Retrieval
from radar2lidar.evaluation.scoring import task_metrics
from radar2lidar.geometry import transform_points
from radar2lidar.preprocessing.polar_images import lidar_scan_context


def _naive(a: np.ndarray, b: np.ndarray) -> tuple[int, float]:
    """Best shift and its cosine, trying every shift in a loop."""
    a = a - a.mean()
    best = (0, -np.inf)
    for s in range(a.shape[1]):
        c = np.roll(b, -s, axis=1) - b.mean()  # column j of c is column j + s of b
        cos = float(np.sum(a * c) / (np.linalg.norm(a) * np.linalg.norm(c)))
        if cos > best[1]:
            best = (s, cos)
    return best


def test_shift_search_equals_the_naive_loop():
    rng = np.random.default_rng(0)
    q, db = rng.normal(size=(3, 5, 12)), rng.normal(size=(7, 5, 12))
    cand = np.array([[0, 3, 6], [1, 2, 5], [4, 4, 0]])
    dist, shift = shift_search(q, db, cand, chunk=2)
    for i in range(3):
        for j, c in enumerate(cand[i]):
            best, cos = _naive(q[i], db[c])
            assert shift[i, j] == best and dist[i, j] == pytest.approx(1 - cos)


def test_rerank_puts_the_rotated_copy_first_and_keeps_the_tail():
    rng = np.random.default_rng(1)
    db = rng.random((20, 8, 24))
    q = np.stack([np.roll(db[7], 5, axis=1), np.roll(db[2], -3, axis=1)])
    first = Retrieval(np.array([[1, 2, 7, 9, 4], [2, 0, 1, 3, 4]]), np.zeros((2, 5)))
    r = rerank(first, q, db, candidates=4)
    assert r.ranking[:, 0].tolist() == [7, 2]
    assert r.ranking[0, 4] == 4 and np.isinf(r.distances[0, 4])  # beyond the re-ranked head
    assert set(r.ranking[0, :4]) == {1, 2, 7, 9}
    np.testing.assert_allclose(r.yaw, shift_to_yaw(np.array([-5, 3]), 24))


def test_reranked_pr_scores_a_hand_computed_case():
    """PR and F1 score the re-ranked pairs by their similarity, best first. One query at x = 0;
    its candidates: a copy of it 100 m away (distance 0), and at its place one frame with
    cosine 1/sqrt(2) and one with cosine 0 at every shift. Worked by hand: the wrong copy
    first (precision 0), then the two true frames (1/2, then 2/3, recall 1/2, then 1)."""
    e0, e1, e2 = [1.0, 0, -1, 0], [1.0, -1, 1, -1], [1.0, 1, -1, -1]
    db = np.array([[e1], [e2], [e0], [e0]])  # [M, 1 ring, 4 sectors]
    db_poses = np.array([[0.0, 0, 0], [0.0, 0, 0], [100.0, 0, 0], [300.0, 0, 0]])
    q_poses = np.array([[0.0, 0, 0]])
    first = Retrieval(np.array([[0, 1, 2, 3]]), np.zeros((1, 4)))
    r = rerank(first, np.array([[e0]]), db, candidates=3)  # frame 3 stays behind, unscored
    assert r.ranking.tolist() == [[2, 1, 0, 3]]
    np.testing.assert_allclose(r.top_similarity, [[0, 1 / np.sqrt(2) - 1, -1]], atol=1e-6)
    m = task_metrics(r, q_poses, db_poses, EvaluationConfig(distance_threshold=5))
    assert m["pr_mode"] == "top-3" and m["pr"]["positives"] == 2
    np.testing.assert_allclose(m["pr"]["precision"], [0, 1 / 2, 2 / 3])
    np.testing.assert_allclose(m["pr"]["recall"], [0, 1 / 2, 1])
    assert m["auc"] == pytest.approx(1 / 2 * 1 / 2 + 1 / 2 * 2 / 3)
    assert m["max_f1"] == pytest.approx(2 * (2 / 3) / (2 / 3 + 1))  # 0.8, both true frames in
    assert m["pr"]["max_f1_threshold"] == pytest.approx(-1, abs=1e-6)
    assert m["recall@1"] == 0.0  # the top-1 is the copy 100 m away


def test_the_yaw_estimate_has_the_sign_of_the_polar_grid():
    """A query at the same place turned 30 degrees left: the estimate must say +30."""
    cfg = RepresentationConfig(lidar_min_points=1)
    rng = np.random.default_rng(2)
    world = np.column_stack([rng.uniform(-60, 60, 4000), rng.uniform(-60, 60, 4000)])
    world = world[np.linalg.norm(world, axis=1) > 5]
    seen = []
    for yaw in (0.0, np.radians(30)):
        local = transform_points(np.array([0.0, 0.0, -yaw]), world)  # world -> vehicle frame
        seen.append(lidar_scan_context(np.column_stack([local, np.zeros(len(local))]), cfg))
    _, shift = shift_search(seen[1][None].astype(float), seen[0][None].astype(float), [[0]])
    assert np.degrees(shift_to_yaw(shift, cfg.sectors))[0, 0] == pytest.approx(30, abs=3.1)


def test_yaw_errors_are_scored_on_correct_matches_only():
    db_poses = np.array([[0.0, 0, 0.0], [50.0, 0, 1.0]])
    q_poses = np.array([[0.5, 0, 0.2], [100.0, 0, 0.0]])
    r = Retrieval(np.array([[0, 1], [1, 0]]), np.zeros((2, 2)), yaw=np.array([0.25, 3.0]))
    m = task_metrics(r, q_poses, db_poses, EvaluationConfig())
    assert m["yaw_error_deg"]["queries"] == 1
    assert m["yaw_error_deg"]["median"] == pytest.approx(np.degrees(0.05))


def test_a_maps_spectra_made_once_change_no_bit_of_the_rerank():
    """One query at a time, a map gathers its candidates' spectra from a table made once; every
    distance, shift and ranking must be the one the per-query FFTs give, whatever the candidates'
    number, repeats and order (pocketfft batches rows, so a batch's size must not matter)."""
    rng = np.random.default_rng(7)
    db_emb = rng.random((300, 40, 120), dtype=np.float32)
    db_sc = (rng.random((300, 40, 120)) * 255).astype(np.uint8)
    db_sc[:, :, 30:41] = 0  # empty columns, as an occluded radar scan has
    spectra, sc_spectra = embedding_spectra(db_emb), column_spectra(db_sc)
    for q in (1, 5, 70):  # one query, a few, more than `shift_search`'s chunk of 64
        q_emb = rng.random((q, 40, 120), dtype=np.float32)
        q_sc = (rng.random((q, 40, 120)) * 255).astype(np.uint8)
        cand = rng.integers(0, 300, (q, 37))
        first = Retrieval(cand, np.zeros(cand.shape, np.float32))
        plain = rerank(first, q_emb, db_emb, 30, ScanContextTerm(q_sc, db_sc, 0.25))
        term = ScanContextTerm(q_sc, db_sc, 0.25, sc_spectra)
        made = rerank(first, q_emb, db_emb, 30, term, spectra)
        for field in ("ranking", "distances", "yaw"):
            assert np.array_equal(getattr(plain, field), getattr(made, field)), (q, field)


def test_scan_context_term_adds_exactly_its_weighted_distance():
    rng = np.random.default_rng(3)
    q_emb, db_emb = rng.normal(size=(4, 6, 24)), rng.normal(size=(30, 6, 24))
    q_sc = (rng.random((4, 6, 24)) < 0.3).astype(np.uint8) * 200
    db_sc = (rng.random((30, 6, 24)) < 0.3).astype(np.uint8)
    cand = rng.integers(0, 30, size=(4, 7))  # repeats across queries too
    emb, shift = shift_search(q_emb, db_emb, cand)
    sc = np.take_along_axis(sc_distance_matrix(q_sc, db_sc), cand, 1)
    dist, fused_shift = rerank_distances(q_emb, db_emb, cand, ScanContextTerm(q_sc, db_sc, 0.5))
    np.testing.assert_allclose(dist, emb + 0.5 * sc, atol=1e-6)
    np.testing.assert_array_equal(fused_shift, shift)  # the yaw stays the embeddings'
    plain, _ = rerank_distances(q_emb, db_emb, cand, ScanContextTerm(q_sc, db_sc, 0.0))
    np.testing.assert_array_equal(plain, emb)


def test_scan_context_term_overturns_a_misleading_embedding_in_both_rerankings():
    """Frame 0 is the query's place by its polar image; frame 1 is a near copy of the query's
    embedding with an unrelated image. Embeddings alone put frame 1 first; with Scan Context
    weighted in, both re-rankings put frame 0 first."""
    rng = np.random.default_rng(4)
    q_emb = rng.normal(size=(1, 6, 24))
    db_emb = np.concatenate([rng.normal(size=(1, 6, 24)), q_emb + 0.3, rng.normal(size=(8, 6, 24))])
    q_sc = (rng.random((1, 6, 24)) < 0.4).astype(np.uint8)
    db_sc = (rng.random((10, 6, 24)) < 0.4).astype(np.uint8)
    db_sc[0] = np.roll(q_sc[0], 3, axis=1)
    first = Retrieval(np.arange(10)[None], np.zeros((1, 10)))
    term = ScanContextTerm(q_sc, db_sc, 2.0)
    assert rerank(first, q_emb, db_emb, candidates=10).ranking[0, 0] == 1
    assert rerank(first, q_emb, db_emb, candidates=10, scan_context=term).ranking[0, 0] == 0
    assert exhaustive_rerank(q_emb, db_emb, 10, candidates=10).ranking[0, 0] == 1
    fused = exhaustive_rerank(q_emb, db_emb, 10, candidates=10, scan_context=term)
    assert fused.ranking[0, 0] == 0 and sorted(fused.ranking[0]) == list(range(10))
