"""Precision-recall over query-database pairs: every pair scoring above a threshold is a match.

The ground truth says pair (i, j) is a true match when the two frames lie within d metres. The
full form thresholds the whole similarity matrix; the streamed form keeps only each query's top-k
pairs (everything else counts as never predicted) yet divides by the true number of matching
pairs, so its recall is exact at high thresholds and a lower bound once the top-k runs out.
A per-query top-1 form (one decision per query, as loop-closure detectors make) is also given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass
class PRCurve:
    precision: np.ndarray  # [T], one point per distinct threshold, thresholds descending
    recall: np.ndarray  # [T]
    thresholds: np.ndarray  # [T]
    max_f1: float
    max_f1_threshold: float
    auc: float  # step-wise area under the curve (average precision)
    positives: int

    def summary(self, points: int = 200) -> dict:
        """JSON-ready scalars plus the curve thinned to about `points` points."""
        step = max(1, len(self.recall) // points)
        keep = np.unique(np.r_[np.arange(0, len(self.recall), step), len(self.recall) - 1])
        keep = keep[keep >= 0]
        return {
            "max_f1": self.max_f1,
            "max_f1_threshold": self.max_f1_threshold,
            "auc": self.auc,
            "positives": self.positives,
            "precision": self.precision[keep].tolist(),
            "recall": self.recall[keep].tolist(),
        }


def pr_curve(scores: np.ndarray, labels: np.ndarray, positives: int | None = None) -> PRCurve:
    """PR curve of 1-D scores (higher = more alike) against bool labels.

    `positives` is the recall denominator; it defaults to labels.sum() and must be given when the
    scored pairs are only a subset of all pairs (streamed top-k).
    """
    scores = np.asarray(scores, np.float64).ravel()
    labels = np.asarray(labels, bool).ravel()
    if scores.shape != labels.shape:
        raise ValueError(f"scores {scores.shape} and labels {labels.shape} differ in size")
    finite = np.isfinite(scores)
    scores, labels = scores[finite], labels[finite]
    n_pos = int(labels.sum()) if positives is None else int(positives)
    if scores.size == 0 or n_pos == 0:
        empty = np.zeros(0)
        return PRCurve(empty, empty, empty, math.nan, math.nan, math.nan, n_pos)
    order = np.argsort(-scores, kind="stable")
    s, lab = scores[order], labels[order]
    tp = np.cumsum(lab)
    fp = np.cumsum(~lab)
    last = np.r_[np.flatnonzero(np.diff(s) != 0), s.size - 1]  # end of each tie group
    tp, fp, thr = tp[last].astype(np.float64), fp[last].astype(np.float64), s[last]
    precision = tp / (tp + fp)
    recall = tp / n_pos
    f1 = np.where(tp > 0, 2 * precision * recall / np.maximum(precision + recall, 1e-300), 0.0)
    best = int(np.argmax(f1))
    auc = float(np.sum(np.diff(np.r_[0.0, recall]) * precision))
    return PRCurve(precision, recall, thr, float(f1[best]), float(thr[best]), auc, n_pos)


def ground_truth_matrix(
    query_poses: np.ndarray, db_poses: np.ndarray, distance: float
) -> np.ndarray:
    """Bool [Q, M]: frames within `distance` metres of each other (planar)."""
    q = np.asarray(query_poses, np.float64)[:, None, :2]
    db = np.asarray(db_poses, np.float64)[None, :, :2]
    return np.linalg.norm(q - db, axis=-1) <= distance


def exclusion_mask(n: int, window: int) -> np.ndarray:
    """Bool [n, n], True for the pairs a loop-closure detector may report.

    Only earlier frames count (j < i - window): the recent past always looks alike, and each
    loop pair is counted once.
    """
    i = np.arange(n)
    return i[None, :] < (i[:, None] - window)


def pr_full(similarity: np.ndarray, gt: np.ndarray, valid: np.ndarray | None = None) -> PRCurve:
    """PR over every (valid) pair of a full similarity matrix [Q, M]."""
    similarity = np.asarray(similarity)
    gt = np.asarray(gt, bool)
    if similarity.shape != gt.shape:
        raise ValueError(f"similarity {similarity.shape} and ground truth {gt.shape} differ")
    if valid is not None:
        return pr_curve(similarity[valid], gt[valid])
    return pr_curve(similarity, gt)


def count_true_pairs(query_poses: np.ndarray, db_poses: np.ndarray, distance: float) -> int:
    """Number of query-database pairs within `distance`, without building the matrix."""
    tree = cKDTree(np.asarray(db_poses, np.float64)[:, :2])
    counts = tree.query_ball_point(
        np.asarray(query_poses, np.float64)[:, :2], r=distance, return_length=True
    )
    return int(np.sum(counts))


def pr_topk(
    top_similarity: np.ndarray,
    top_index: np.ndarray,
    query_poses: np.ndarray,
    db_poses: np.ndarray,
    distance: float,
) -> PRCurve:
    """Streamed PR from each query's top-k pairs [Q, k], with the exact positive count."""
    top_index = np.asarray(top_index, np.int64)
    q = np.asarray(query_poses, np.float64)[:, None, :2]
    db = np.asarray(db_poses, np.float64)[np.clip(top_index, 0, None), :2]
    labels = (np.linalg.norm(db - q, axis=-1) <= distance) & (top_index >= 0)
    scores = np.where(top_index >= 0, np.asarray(top_similarity, np.float64), -np.inf)
    return pr_curve(scores, labels, count_true_pairs(query_poses, db_poses, distance))


def pr_top1(top1_similarity: np.ndarray, correct: np.ndarray, matchable: np.ndarray) -> PRCurve:
    """One decision per query: accept its top-1 when similar enough.

    Precision is over accepted queries; recall divides by the queries that have a true match.
    """
    return pr_curve(top1_similarity, correct, int(np.asarray(matchable, bool).sum()))
