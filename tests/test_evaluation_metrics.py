"""Recall@N, precision-recall and loop closure on small cases checked by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from radar2lidar.evaluation.loop_closure import loop_closure, loop_closure_streamed
from radar2lidar.evaluation.metrics import one_percent_n, recall_at_n
from radar2lidar.evaluation.precision_recall import (
    count_true_pairs,
    exclusion_mask,
    ground_truth_matrix,
    pr_curve,
    pr_full,
    pr_top1,
    pr_topk,
)

# database frames every 10 m along x; queries at 1 m, 14 m and 100 m (no match within 3 m)
DB = np.array([[0.0, 0, 0], [10, 0, 0], [20, 0, 0], [30, 0, 0]])
Q = np.array([[1.0, 0, 0], [14, 0, 0], [100, 0, 0]])


def test_recall_both_denominators():
    ranking = np.array([[0, 1], [2, 1], [3, 2]])  # hit at 1; miss at 1 but 11 m <- no match
    r = recall_at_n(ranking, Q, DB, distance=3.0, max_n=2)
    assert r["queries"] == 3 and r["queries_with_match"] == 1
    assert r["recall@n"] == pytest.approx([1 / 3, 1 / 3])
    assert r["recall@1_matched"] == pytest.approx(1.0)
    r = recall_at_n(ranking, Q, DB, distance=5.0, max_n=2)  # query 2 now matches frame 1 (4 m)
    assert r["queries_with_match"] == 2
    assert r["recall@n"] == pytest.approx([1 / 3, 2 / 3])
    assert r["recall@n_matched"] == pytest.approx([0.5, 1.0])


def test_recall_at_one_percent_and_missing_entries():
    assert one_percent_n(50) == 1 and one_percent_n(250) == 2 and one_percent_n(1000) == 10
    ranking = np.array([[-1, 0], [1, -1], [0, 1]])
    r = recall_at_n(ranking, Q, DB, distance=5.0, max_n=5)
    assert len(r["recall@n"]) == 2  # curve limited by the ranking length
    assert r["recall@n"] == pytest.approx([1 / 3, 2 / 3])
    assert r["recall@1%"] == pytest.approx(1 / 3)


def test_pr_curve_by_hand():
    pr = pr_curve([0.9, 0.8, 0.7, 0.6], [1, 0, 1, 0])
    np.testing.assert_allclose(pr.precision, [1, 0.5, 2 / 3, 0.5])
    np.testing.assert_allclose(pr.recall, [0.5, 0.5, 1, 1])
    assert pr.max_f1 == pytest.approx(0.8) and pr.max_f1_threshold == pytest.approx(0.7)
    assert pr.auc == pytest.approx(0.5 + 0.5 * 2 / 3)


def test_pr_ties_are_one_threshold_and_empty_is_nan():
    pr = pr_curve([1.0, 1.0, 0.5], [1, 0, 1])
    np.testing.assert_allclose(pr.precision, [0.5, 2 / 3])
    np.testing.assert_allclose(pr.recall, [0.5, 1.0])
    assert math.isnan(pr_curve([0.3, 0.2], [0, 0]).max_f1)
    assert pr_curve([0.3], [1], positives=4).recall[0] == pytest.approx(0.25)


def test_ground_truth_and_pair_count():
    gt = ground_truth_matrix(Q, DB, 5.0)
    assert gt.tolist() == [[True, False, False, False], [False, True, False, False], [False] * 4]
    rng = np.random.default_rng(0)
    a, b = rng.uniform(0, 50, (40, 3)), rng.uniform(0, 50, (30, 3))
    assert count_true_pairs(a, b, 6.0) == ground_truth_matrix(a, b, 6.0).sum()


def test_streamed_pr_equals_full_when_k_covers_all_and_bounds_it_otherwise():
    rng = np.random.default_rng(1)
    qp, dp = rng.uniform(0, 30, (25, 3)), rng.uniform(0, 30, (40, 3))
    gt = ground_truth_matrix(qp, dp, 4.0)
    sim = gt * 1.0 + rng.normal(0, 0.7, gt.shape)
    full = pr_full(sim, gt)
    order = np.argsort(-sim, axis=1)
    same = pr_topk(np.take_along_axis(sim, order, 1), order, qp, dp, 4.0)
    np.testing.assert_allclose(same.recall, full.recall)
    assert same.max_f1 == pytest.approx(full.max_f1) and same.auc == pytest.approx(full.auc)
    cut = pr_topk(np.take_along_axis(sim, order[:, :3], 1), order[:, :3], qp, dp, 4.0)
    assert cut.positives == full.positives
    assert cut.recall[-1] <= full.recall[-1] and cut.auc <= full.auc + 1e-12
    np.testing.assert_allclose(cut.precision[:5], full.precision[:5])  # same top pairs


def test_pr_top1_counts_matchable_queries():
    pr = pr_top1(np.array([0.9, 0.5, 0.1]), np.array([True, False, True]), np.array([1, 1, 0]))
    assert pr.positives == 2
    np.testing.assert_allclose(pr.recall, [0.5, 0.5, 1.0])


def test_exclusion_mask():
    m = exclusion_mask(5, 1)
    assert m.sum() == 6 and m[4, 2] and not m[4, 3] and not m[2, 4] and not m.diagonal().any()


def test_loop_closure_out_and_back():
    # drive 0..9 along x (1 m steps), then come back 9..0: frames 10..19 revisit 9..0
    xs = np.r_[np.arange(10.0), np.arange(9.0, -1, -1)]
    poses = np.column_stack([xs, np.zeros(20), np.zeros(20)])
    sim = -np.abs(xs[:, None] - xs[None, :])  # a perfect place descriptor
    sim[15, :] = -5.0  # frame 15 sees nothing useful: its best is frame 0 (tie -> first)
    lc = loop_closure(sim, poses, distance=0.5, window=3)
    assert lc.matchable.sum() == 8  # frames 12..19 have an old-enough frame at the same place
    assert lc.top1[19] == 0 and lc.top1[12] == 7 and lc.top1[2] == -1
    assert lc.correct[12:].sum() == 7 and not lc.correct[15]
    assert lc.detector.max_f1 > 0.9
    assert lc.pairs.positives == int(
        (ground_truth_matrix(poses, poses, 0.5) & exclusion_mask(20, 3)).sum()
    )


@settings(max_examples=40, deadline=None)
@given(
    scores=st.lists(st.integers(0, 6), min_size=1, max_size=30),
    seed=st.integers(0, 1000),
)
def test_pr_curve_equals_brute_force_thresholds(scores, seed):
    labels = np.random.default_rng(seed).random(len(scores)) < 0.5
    s = np.asarray(scores, float)
    pr = pr_curve(s, labels)
    if labels.sum() == 0:
        assert math.isnan(pr.max_f1)
        return
    for thr, p, r in zip(pr.thresholds, pr.precision, pr.recall, strict=True):
        accepted = s >= thr
        tp = (accepted & labels).sum()
        assert p == pytest.approx(tp / accepted.sum()) and r == pytest.approx(tp / labels.sum())
    np.testing.assert_array_equal(pr.thresholds, np.unique(s)[::-1])


def test_streamed_loop_closure_equals_full():
    rng = np.random.default_rng(3)
    t = np.linspace(0, 4 * np.pi, 90)  # two laps of a 20 m circle
    poses = np.column_stack([20 * np.cos(t), 20 * np.sin(t), t]) + rng.normal(0, 0.3, (90, 3))
    gt = ground_truth_matrix(poses, poses, 3.0)
    sim = gt * 1.0 + rng.normal(0, 0.5, gt.shape)
    full = loop_closure(sim, poses, 3.0, window=10)
    blocks = ((s, sim[s : s + 17]) for s in range(0, 90, 17))
    streamed = loop_closure_streamed(blocks, poses, 3.0, window=10, top_k=90)
    np.testing.assert_array_equal(streamed.top1, full.top1)
    np.testing.assert_array_equal(streamed.matchable, full.matchable)
    np.testing.assert_array_equal(streamed.detected, full.detected)
    assert streamed.pairs.positives == full.pairs.positives
    assert streamed.pairs.max_f1 == pytest.approx(full.pairs.max_f1)
    assert streamed.detector.max_f1 == pytest.approx(full.detector.max_f1)
    cut = loop_closure_streamed(((0, sim),), poses, 3.0, window=10, top_k=3)
    assert cut.pairs.positives == full.pairs.positives and cut.pairs.auc <= full.pairs.auc
    np.testing.assert_array_equal(cut.top1, full.top1)  # the detector view stays exact
