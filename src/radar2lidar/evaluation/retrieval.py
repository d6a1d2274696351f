"""Retrieval of one method on one task (paper Sec. 4.1): a ranking of database frames per query.

Learned descriptors are compared by Euclidean distance; Scan Context by its own shift-searched
distance with ring-key candidates for top-1, as the paper runs it. Similarity is always minus the
distance (higher = more alike). Everything here works on plain arrays, without a model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from radar2lidar.baselines.scan_context import (
    candidate_count,
    sc_distance_matrix,
    sc_distance_topk,
    scan_context_retrieve,
)
from radar2lidar.config import EvaluationConfig
from radar2lidar.evaluation.knn import knn_from_config, pairwise_distances
from radar2lidar.evaluation.metrics import one_percent_n


@dataclass
class Retrieval:
    ranking: np.ndarray  # [Q, K] database indices, best first
    distances: np.ndarray  # [Q, K] descriptor distances of the ranking
    similarity: np.ndarray | None = None  # full [Q, M] similarity when it fits in memory
    top_similarity: np.ndarray | None = None  # [Q, k] for the streamed PR otherwise
    top_index: np.ndarray | None = None
    yaw: np.ndarray | None = None  # [Q] estimated query-minus-database yaw of the top-1 (rad)


def ranking_length(n_db: int, cfg: EvaluationConfig) -> int:
    return min(n_db, max(cfg.max_n, one_percent_n(n_db)))


def fits_in_memory(n_q: int, n_db: int, cfg: EvaluationConfig) -> bool:
    """Whether the full [Q, M] similarity matrix is kept (else PR is streamed top-k)."""
    return n_q * n_db <= cfg.full_matrix_max_pairs


def retrieve_descriptors(
    query: np.ndarray, database: np.ndarray, cfg: EvaluationConfig, *, with_pr: bool = True
) -> Retrieval:
    """Nearest signatures through the configured index, plus what the PR curve needs."""
    k = ranking_length(len(database), cfg)
    streamed = with_pr and not fits_in_memory(len(query), len(database), cfg)
    dist, idx = knn_from_config(database, query, max(k, cfg.pr_top_k) if streamed else k, cfg)
    r = Retrieval(idx[:, :k], dist[:, :k])
    if streamed:
        r.top_similarity, r.top_index = -dist, idx
    elif with_pr:
        r.similarity = -pairwise_distances(database, query)
    return r


def _fill_ranking(cand, cand_dist, order, order_dist, k: int):
    """Candidates first (the paper's top-1), then the best remaining frames by full distance."""
    is_cand = (order[:, :, None] == cand[:, None, :]).any(axis=2)
    perm = np.argsort(is_cand, axis=1, kind="stable")[:, : max(0, k - cand.shape[1])]
    ranking = np.concatenate([cand, np.take_along_axis(order, perm, 1)], axis=1)[:, :k]
    dist = np.concatenate([cand_dist, np.take_along_axis(order_dist, perm, 1)], axis=1)[:, :k]
    return ranking, dist


def retrieve_scan_context(
    query: np.ndarray,
    database: np.ndarray,
    cfg: EvaluationConfig,
    *,
    with_pr: bool = True,
    exhaustive: bool = False,
    device: str | None = None,
) -> Retrieval:
    """Scan Context: ring-key candidates re-ranked for top-1 (the paper's form) or, when
    `exhaustive`, every database frame at every shift; all pairs for recall@N and PR."""
    if exhaustive:
        return _retrieve_scan_context_exhaustive(query, database, cfg, with_pr, device)
    sc = scan_context_retrieve(query, database, cfg.sc_candidate_fraction)
    if not with_pr:
        return Retrieval(sc.candidates, sc.distances)
    k = ranking_length(len(database), cfg)
    c = candidate_count(len(database), cfg.sc_candidate_fraction)
    if fits_in_memory(len(query), len(database), cfg):
        full = sc_distance_matrix(query, database, device=device)
        order = np.argsort(full, axis=1, kind="stable")[:, : min(len(database), k + c)]
        ranking, dist = _fill_ranking(
            sc.candidates, sc.distances, order, np.take_along_axis(full, order, 1), k
        )
        return Retrieval(ranking, dist, similarity=-full)
    top_d, top_i = sc_distance_topk(query, database, max(cfg.pr_top_k, k + c), device=device)
    ranking, dist = _fill_ranking(sc.candidates, sc.distances, top_i, top_d, k)
    return Retrieval(ranking, dist, top_similarity=-top_d, top_index=top_i)


def _retrieve_scan_context_exhaustive(
    query: np.ndarray, database: np.ndarray, cfg: EvaluationConfig, with_pr: bool, device
) -> Retrieval:
    k = ranking_length(len(database), cfg)
    if with_pr and fits_in_memory(len(query), len(database), cfg):
        full = sc_distance_matrix(query, database, device=device)
        ranking = np.argsort(full, axis=1, kind="stable")[:, :k]
        return Retrieval(ranking, np.take_along_axis(full, ranking, 1), similarity=-full)
    top_d, top_i = sc_distance_topk(
        query, database, max(cfg.pr_top_k, k) if with_pr else k, device=device
    )
    r = Retrieval(top_i[:, :k], top_d[:, :k])
    if with_pr:
        r.top_similarity, r.top_index = -top_d, top_i
    return r
