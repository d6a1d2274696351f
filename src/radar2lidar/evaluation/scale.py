"""What a retrieval loses as its database grows: recall at several distances, where the true
place ranks, and whether it survives a shortlist."""

from __future__ import annotations

import numpy as np

from radar2lidar.evaluation.metrics import recall_by_distance, true_place_rank

SHORTLIST = 100  # the re-ranking's candidates: a true place beyond them is lost to it


def scale_metrics(
    ranking: np.ndarray,
    query_poses: np.ndarray,
    db_poses: np.ndarray,
    distances: tuple[float, ...],
    rank_distance: float,
) -> dict:
    """Recall@1 within each of `distances` metres, and the median and worst 1-based rank of the
    first frame within `rank_distance` with the share of queries whose true place is in the first
    `SHORTLIST`. A rank beyond the ranking [Q, K] counts as K + 1 (reported as a lower bound)."""
    recall = recall_by_distance(ranking, query_poses, db_poses, distances)
    rank = true_place_rank(ranking, query_poses, db_poses, rank_distance)
    rank = rank[~np.isnan(rank)]
    beyond = ranking.shape[1] + 1.0
    rank = np.where(np.isinf(rank), beyond, rank)
    out = {"recall@1_by_distance": recall, "queries_with_a_true_place": int(len(rank))}
    if len(rank):
        out |= {
            "median_rank": float(np.median(rank)),
            "worst_rank": float(rank.max()),
            "worst_rank_is_lower_bound": bool(rank.max() >= beyond),
            f"share_in_first_{SHORTLIST}": float(np.mean(rank <= SHORTLIST)),
        }
    return out
