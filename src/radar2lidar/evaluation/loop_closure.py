"""Single-session loop closure: one session against itself, ignoring the recent past.

Frame i may only close a loop with an earlier frame j < i - window: neighbours in time always
look alike and would flood the detector with trivial matches. Two views are reported: PR over all
remaining pairs of the similarity matrix, and the detector view, one decision per frame (accept
its best earlier frame when similar enough), which also gives the loops drawn on the trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from radar2lidar.evaluation.precision_recall import (
    PRCurve,
    exclusion_mask,
    ground_truth_matrix,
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
    detector = pr_top1(np.where(has_candidate, top1_sim, -np.inf), correct, matchable)
    thr = detector.max_f1_threshold
    detected = has_candidate & (top1_sim >= thr) if np.isfinite(thr) else np.zeros(n, bool)
    return LoopClosureResult(pairs, detector, top1, top1_sim, correct, matchable, detected)
