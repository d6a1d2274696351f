"""Single-session loop closure: one session against itself, ignoring the recent past.

Frame i may only close a loop with an earlier frame j < i - window: neighbours in time always
look alike and would flood the detector with trivial matches. Two views are reported: PR over all
remaining pairs of the similarity matrix, and the detector view, one decision per frame (accept
its best earlier frame when similar enough), which also gives the loops drawn on the trajectory.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from radar2lidar.evaluation.precision_recall import (
    PRCurve,
    exclusion_mask,
    ground_truth_matrix,
    pr_curve,
    pr_full,
    pr_top1,
)


@dataclass
class LoopClosureResult:
    pairs: PRCurve  # over every pair j < i - window
    detector: PRCurve  # one decision per frame
    top1: np.ndarray  # [N] best earlier frame, -1 where none is old enough
    top1_similarity: np.ndarray  # [N]
    correct: np.ndarray  # [N] top-1 within the distance threshold
    matchable: np.ndarray  # [N] some earlier frame lies within the threshold
    detected: np.ndarray  # [N] accepted at the detector's max-F1 threshold

    def summary(self) -> dict:
        return {
            "pairs": self.pairs.summary(),
            "detector": self.detector.summary(),
            "frames_with_loop": int(self.matchable.sum()),
            "detected": int(self.detected.sum()),
            "detected_correct": int((self.detected & self.correct).sum()),
        }


def loop_closure(
    similarity: np.ndarray, poses: np.ndarray, distance: float, window: int
) -> LoopClosureResult:
    """Loop closure from a session's self-similarity [N, N] (higher = more alike)."""
    similarity = np.asarray(similarity, np.float64)
    n = len(poses)
    if similarity.shape != (n, n):
        raise ValueError(f"similarity must be [{n}, {n}] for {n} poses, got {similarity.shape}")
    valid = exclusion_mask(n, window)
    gt = ground_truth_matrix(poses, poses, distance)
    pairs = pr_full(similarity, gt, valid)
    masked = np.where(valid, similarity, -np.inf)
    top1 = np.argmax(masked, axis=1)
    top1_sim = masked[np.arange(n), top1]
    has_candidate = valid.any(axis=1)
    top1 = np.where(has_candidate, top1, -1)
    correct = has_candidate & gt[np.arange(n), np.clip(top1, 0, None)]
    matchable = (gt & valid).any(axis=1)
    return _finish(pairs, top1, top1_sim, has_candidate, correct, matchable)


def _finish(pairs, top1, top1_sim, has_candidate, correct, matchable) -> LoopClosureResult:
    detector = pr_top1(np.where(has_candidate, top1_sim, -np.inf), correct, matchable)
    thr = detector.max_f1_threshold
    detected = has_candidate & (top1_sim >= thr) if np.isfinite(thr) else np.zeros(len(top1), bool)
    return LoopClosureResult(pairs, detector, top1, top1_sim, correct, matchable, detected)


def loop_closure_streamed(
    rows: Iterable[tuple[int, np.ndarray]],
    poses: np.ndarray,
    distance: float,
    window: int,
    top_k: int = 1000,
) -> LoopClosureResult:
    """Loop closure from blocks of self-similarity rows (start, [c, N]) for long sessions.

    Memory is one block plus top_k pairs per frame; the pair-wise PR keeps each frame's top_k
    earlier frames (a lower bound on recall, as in the multi-session streamed PR) and divides by
    the exact count of loop pairs; the detector view is exact.
    """
    poses = np.asarray(poses, np.float64)
    n = len(poses)
    pairs_ij = cKDTree(poses[:, :2]).query_pairs(distance, output_type="ndarray")
    loop_pairs = pairs_ij[pairs_ij[:, 1] - pairs_ij[:, 0] > window]  # (earlier, later)
    matchable = np.zeros(n, bool)
    matchable[loop_pairs[:, 1]] = True
    top1 = np.full(n, -1, np.int64)
    top1_sim = np.full(n, -np.inf)
    scores, labels = [], []
    for start, block in rows:
        block = np.asarray(block, np.float64)
        i = np.arange(start, start + len(block))
        valid = np.arange(n)[None, :] < (i[:, None] - window)
        masked = np.where(valid, block, -np.inf)
        best = np.argmax(masked, axis=1)
        top1[i] = np.where(valid.any(axis=1), best, -1)
        top1_sim[i] = masked[np.arange(len(i)), best]
        k = min(top_k, n)
        idx = (
            np.argpartition(-masked, k - 1, axis=1)[:, :k]
            if k < n
            else np.tile(np.arange(n), (len(i), 1))
        )
        sc = np.take_along_axis(masked, idx, axis=1)
        near = np.linalg.norm(poses[idx, :2] - poses[i, None, :2], axis=-1) <= distance
        keep = np.isfinite(sc)
        scores.append(sc[keep])
        labels.append(near[keep])
    pairs = pr_curve(np.concatenate(scores), np.concatenate(labels), len(loop_pairs))
    has_candidate = top1 >= 0
    safe = np.clip(top1, 0, None)
    correct = has_candidate & (np.linalg.norm(poses[safe, :2] - poses[:, :2], axis=1) <= distance)
    return _finish(pairs, top1, top1_sim, has_candidate, correct, matchable)
