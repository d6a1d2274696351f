"""Recall@N of a retrieval against the poses, with both denominators used in the literature.

A query is a hit at N when any of its top-N database frames lies within d metres of it (planar
distance). The paper divides by all queries; OpenPlaceRecognition divides only by queries that
have a true match within d, which never penalises a method for places absent from the map.
Both are reported so numbers can be compared with either source.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.spatial import cKDTree


def _xy(poses: np.ndarray) -> np.ndarray:
    poses = np.asarray(poses, np.float64)
    if poses.ndim != 2 or poses.shape[1] < 2:
        raise ValueError(f"poses must be [N, 2+] (x, y, ...), got shape {poses.shape}")
    return poses[:, :2]


def nearest_database_distance(query_poses: np.ndarray, db_poses: np.ndarray) -> np.ndarray:
    """Planar distance from each query to its closest database frame, metres [Q]."""
    dist, _ = cKDTree(_xy(db_poses)).query(_xy(query_poses), k=1)
    return np.asarray(dist, np.float64)


def retrieved_distances(
    query_poses: np.ndarray, db_poses: np.ndarray, ranking: np.ndarray
) -> np.ndarray:
    """Planar distance between each query and each of its retrieved frames [Q, K] (NaN for -1)."""
    q, db = _xy(query_poses), _xy(db_poses)
    ranking = np.asarray(ranking, np.int64)
    out = np.linalg.norm(db[np.clip(ranking, 0, None)] - q[:, None, :], axis=-1)
    out[ranking < 0] = np.nan
    return out


def one_percent_n(database_size: int) -> int:
    """N for recall@1 %: one percent of the database, at least one frame."""
    return max(1, int(round(0.01 * database_size)))


def recall_at_n(
    ranking: np.ndarray,
    query_poses: np.ndarray,
    db_poses: np.ndarray,
    distance: float,
    max_n: int = 25,
) -> dict[str, Any]:
    """Recall@1..max_n for a ranking [Q, K] of database indices (best first, -1 = none).

    Returns recall@1 and the recall@N curve under both denominators, recall@1 %, and the query
    counts, all as plain Python values ready for JSON.
    """
    ranking = np.asarray(ranking, np.int64)
    if ranking.ndim != 2 or ranking.shape[0] != len(query_poses):
        raise ValueError(f"ranking must be [Q, K] with Q = {len(query_poses)}, got {ranking.shape}")
    n_q, n_db = len(query_poses), len(db_poses)
    hit_at = retrieved_distances(query_poses, db_poses, ranking) <= distance  # NaN -> False
    cum = np.logical_or.accumulate(hit_at, axis=1) if hit_at.shape[1] else hit_at
    n_curve = min(max_n, ranking.shape[1])
    matchable = nearest_database_distance(query_poses, db_poses) <= distance
    n_match = int(matchable.sum())

    def rate(hits: np.ndarray, mask: np.ndarray | None = None) -> float:
        if mask is not None:
            hits = hits[mask]
        return float(hits.mean()) if hits.size else math.nan

    curve_all = [rate(cum[:, n]) for n in range(n_curve)]
    curve_match = [rate(cum[:, n], matchable) for n in range(n_curve)]
    n1 = one_percent_n(n_db)
    r1pct = rate(cum[:, n1 - 1]) if n1 <= ranking.shape[1] else math.nan
    return {
        "distance": float(distance),
        "queries": n_q,
        "queries_with_match": n_match,
        "recall@1": curve_all[0] if curve_all else math.nan,
        "recall@1_matched": curve_match[0] if curve_match else math.nan,
        "recall@n": curve_all,
        "recall@n_matched": curve_match,
        "recall@1%": r1pct,
        "one_percent_n": n1,
    }


def recall_by_distance(
    ranking: np.ndarray, query_poses: np.ndarray, db_poses: np.ndarray, distances
) -> dict[str, float]:
    """{'3': recall@1 within 3 m, ...} for each of `distances` metres."""
    return {
        f"{d:g}": recall_at_n(ranking[:, :1], query_poses, db_poses, d, 1)["recall@1"]
        for d in distances
    }


def top1_correct(
    ranking: np.ndarray, query_poses: np.ndarray, db_poses: np.ndarray, distance: float
) -> np.ndarray:
    """Bool [Q]: whether each query's top-1 lies within `distance` metres."""
    d = retrieved_distances(query_poses, db_poses, np.asarray(ranking)[:, :1])[:, 0]
    return d <= distance


def true_place_rank(
    ranking: np.ndarray, query_poses: np.ndarray, db_poses: np.ndarray, distance: float
) -> np.ndarray:
    """float [Q]: the 1-based position of each query's first retrieved frame within `distance`
    metres; inf when the ranking [Q, K] holds none (the true place ranks beyond K), NaN when no
    database frame is that close at all."""
    hit = retrieved_distances(query_poses, db_poses, ranking) <= distance
    rank = np.where(hit.any(axis=1), hit.argmax(axis=1) + 1.0, np.inf)
    rank[nearest_database_distance(query_poses, db_poses) > distance] = np.nan
    return rank
