"""Metric localisation scores: position and yaw errors, recall by distance, and the
precision-recall of accepted poses (each pose is one decision; recall is over all scans)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from radar2lidar.evaluation.precision_recall import pr_curve
from radar2lidar.geometry import wrap_angle


def pose_errors(estimate: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position error m, absolute yaw error deg), each [N]."""
    est, gt = np.asarray(estimate, np.float64), np.asarray(truth, np.float64)
    pos = np.hypot(*(est[:, :2] - gt[:, :2]).T)
    return pos, np.abs(np.rad2deg(wrap_angle(est[:, 2] - gt[:, 2])))


def _spread(x: np.ndarray) -> dict[str, float | None]:
    if len(x) == 0:
        return {"median": None, "p90": None}
    return {"median": float(np.median(x)), "p90": float(np.percentile(x, 90))}


def localization_metrics(
    estimate: np.ndarray,
    truth: np.ndarray,
    recall_m: Sequence[float] = (3.0, 5.0, 10.0),
    correct_m: float = 3.0,
) -> dict:
    """Recall at each distance, and errors over all scans and over the correct ones (those
    within `correct_m`, where the place was right and the metric error is what remains)."""
    pos, yaw = pose_errors(estimate, truth)
    ok = pos <= correct_m
    return {
        "scans": len(pos),
        "recall": {f"{d:g}": float(np.mean(pos <= d)) for d in recall_m},
        "position_error_m": _spread(pos),
        "yaw_error_deg": _spread(yaw),
        "correct_m": correct_m,
        "correct": {"position_error_m": _spread(pos[ok]), "yaw_error_deg": _spread(yaw[ok])},
    }


def accepted_pr(scores: np.ndarray, position_error: np.ndarray, correct_m: float):
    """PR curve of accepting poses by score: a pose is a true positive when it is correct."""
    return pr_curve(scores, np.asarray(position_error) <= correct_m, positives=len(scores))
