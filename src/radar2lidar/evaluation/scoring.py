"""The figures of one retrieval against the poses: recall@N, top-1 PR and pair-wise PR."""

from __future__ import annotations

import math

import numpy as np

from radar2lidar.config import EvaluationConfig
from radar2lidar.evaluation.metrics import (
    nearest_database_distance,
    recall_at_n,
    recall_by_distance,
    top1_correct,
    true_place_rank,
)
from radar2lidar.evaluation.precision_recall import ground_truth_matrix, pr_full, pr_top1, pr_topk
from radar2lidar.evaluation.retrieval import Retrieval
from radar2lidar.geometry import wrap_angle


def task_metrics(
    r: Retrieval,
    query_poses: np.ndarray,
    db_poses: np.ndarray,
    cfg: EvaluationConfig,
    distance: float | None = None,
) -> dict:
    """Recall@N under both denominators, recall@1 at each of `cfg.recall_distances`, the median
    rank of the true place and, when similarities were kept, PR / max F1 / AUC."""
    d = cfg.distance_threshold if distance is None else distance
    out = recall_at_n(r.ranking, query_poses, db_poses, d, cfg.max_n)
    out["recall@1_by_distance"] = recall_by_distance(
        r.ranking, query_poses, db_poses, cfg.recall_distances
    )
    # where the true place ranks: None when the median lies beyond the ranking's length
    rank = true_place_rank(r.ranking, query_poses, db_poses, d)
    rank = rank[~np.isnan(rank)]
    median = float(np.median(rank)) if len(rank) else math.inf
    out["median_true_rank"] = median if math.isfinite(median) else None
    out["ranking_length"] = int(r.ranking.shape[1])
    if r.yaw is not None:
        out["yaw_error_deg"] = yaw_errors(r, query_poses, db_poses, d)
    # the per-query form many place-recognition papers plot: accept each top-1 above a threshold
    matchable = nearest_database_distance(query_poses, db_poses) <= d
    top1 = pr_top1(-r.distances[:, 0], top1_correct(r.ranking, query_poses, db_poses, d), matchable)
    out["top1_pr"] = top1.summary()
    out["top1_max_f1"] = top1.max_f1
    if r.similarity is not None:
        pr = pr_full(r.similarity, ground_truth_matrix(query_poses, db_poses, d))
        out["pr_mode"] = "full"
    elif r.top_similarity is not None:
        pr = pr_topk(r.top_similarity, r.top_index, query_poses, db_poses, d)
        out["pr_mode"] = f"top-{r.top_index.shape[1]}"
    else:
        return out
    out["pr"] = pr.summary()
    out["max_f1"], out["auc"] = pr.max_f1, pr.auc
    # share of true pairs the scored pairs contain: 1 for the full form, < 1 when top-k truncates
    out["pr_coverage"] = float(pr.recall[-1]) if len(pr.recall) else math.nan
    return out


def yaw_errors(r: Retrieval, query_poses: np.ndarray, db_poses: np.ndarray, d: float) -> dict:
    """Median and 90th percentile of |estimated - true| relative yaw over the queries whose
    top-1 is right (a wrong place has no true relative yaw), in degrees."""
    ok = top1_correct(r.ranking, query_poses, db_poses, d)
    top = r.ranking[ok, 0]
    true = np.asarray(query_poses)[ok, 2] - np.asarray(db_poses)[top, 2]
    err = np.degrees(np.abs(wrap_angle(r.yaw[ok] - true)))
    if not len(err):
        return {"queries": 0, "median": None, "p90": None}
    return {
        "queries": int(len(err)),
        "median": float(np.median(err)),
        "p90": float(np.percentile(err, 90)),
    }
