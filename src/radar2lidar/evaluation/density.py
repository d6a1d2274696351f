"""The shortlist scaled by each place's neighbourhood (the contextual dissimilarity measure of
Jégou et al., CVPR 2007, in its non-iterative form).

A query off the learned distribution (real radar, for a model trained on simulation) is nearest
to the places that are near everything, the hubs of the database's densest regions. Dividing the
distance to a place by the square root of its mean distance to its nearest other places asks a
place that resembles many others to be nearer before it counts as near. With an approximate
index (map scale), the pool is put in that order by its distances in the index's principal axes,
so that no more places are measured in full than the index's own search measures.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from radar2lidar.config import EvaluationConfig
from radar2lidar.evaluation.ann import IndexPlan, exact_rerank, index_candidates, project
from radar2lidar.evaluation.knn import auto_index, auto_projections, indexed_plan, knn_from_config
from radar2lidar.evaluation.retrieval import Retrieval

EXCLUDED_M = 80.0  # the sensor's range: a place's own street seen again is not another place
REFERENCE_PLACES = 10_000  # the database rows each place's neighbours are sought among
ROWS_PER_BLOCK = 1024


def place_scales(signatures: np.ndarray, positions: np.ndarray, neighbours: int) -> np.ndarray:
    """[N] each place's mean signature distance to its `neighbours` nearest signatures among up
    to `REFERENCE_PLACES` evenly spaced places of the same database more than `EXCLUDED_M` from
    it (fewer where fewer are that far; the median scale where none is)."""
    sig = np.ascontiguousarray(signatures, np.float32)
    xy = np.asarray(positions, np.float64)[:, :2]
    ref = np.unique(np.linspace(0, len(sig) - 1, min(len(sig), REFERENCE_PLACES)).round())
    ref = ref.astype(np.int64)
    ref_sig, ref_tree = sig[ref], cKDTree(xy[ref])
    ref_norm = (ref_sig * ref_sig).sum(1)
    k = min(neighbours, len(ref))
    scales = np.full(len(sig), np.nan, np.float32)
    for start in range(0, len(sig), ROWS_PER_BLOCK):
        rows = slice(start, start + ROWS_PER_BLOCK)
        block = sig[rows]
        d2 = (block * block).sum(1)[:, None] + ref_norm[None, :] - 2.0 * block @ ref_sig.T
        d = np.sqrt(np.maximum(d2, 0.0))
        near = cKDTree(xy[rows]).sparse_distance_matrix(ref_tree, EXCLUDED_M, output_type="ndarray")
        d[near["i"], near["j"]] = np.inf
        nearest = np.partition(d, k - 1, axis=1)[:, :k]
        finite = np.isfinite(nearest)
        counted = finite.sum(1)
        total = np.where(finite, nearest, 0.0).sum(1)
        scales[rows] = np.where(counted > 0, total / np.maximum(counted, 1), np.nan)
    known = np.isfinite(scales)
    scales[~known] = np.median(scales[known]) if known.any() else 1.0
    return np.maximum(scales, np.finfo(np.float32).tiny)


def rescaled_shortlist(
    first: Retrieval, scales: np.ndarray, exponent: float, pool: int
) -> Retrieval:
    """`first` with its first `pool` places re-ordered by distance / scale**exponent (the rest
    of its ranking keeps its order behind them); distances are the rescaled ones."""
    k = min(pool, first.ranking.shape[1])
    head = first.ranking[:, :k]
    dist = first.distances[:, :k] / scales[head] ** exponent
    order = np.argsort(dist, axis=1, kind="stable")
    ranking = np.concatenate([np.take_along_axis(head, order, 1), first.ranking[:, k:]], axis=1)
    tail = np.full(first.ranking[:, k:].shape, np.inf, np.float32)
    distances = np.concatenate([np.take_along_axis(dist, order, 1), tail], axis=1)
    return Retrieval(ranking, distances.astype(np.float32))


def rescaled_index_shortlist(
    database: np.ndarray,
    queries: np.ndarray,
    plan: IndexPlan,
    pool: int,
    scales: np.ndarray,
    exponent: float,
) -> Retrieval | None:
    """`rescaled_shortlist` of an IVF-PQ index's `pool` candidates that measures only the
    index's own shortlist (`plan.shortlist`) in full: the pool ordered by its exact distances in
    the index's principal axes / scale**exponent, and its first `plan.shortlist` by the full
    ones. None where the index keeps every dimension (then the full pool is as cheap).
    Measuring all of the pool in full cost up to 3 ms a query among 100,000 places."""
    db, q = np.ascontiguousarray(database, np.float32), np.ascontiguousarray(queries, np.float32)
    projections = auto_projections(db, plan)
    if projections is None:
        return None
    axes, rows, row_norms = projections
    index, norms = auto_index(db, plan)
    cand = index_candidates(index, plan, q, pool)
    near_d, near_i = exact_rerank(rows, project(axes, q), cand, pool, norms=row_norms)
    order = rescaled_shortlist(Retrieval(near_i, near_d), scales, exponent, pool).ranking
    measured = min(plan.shortlist, pool)
    head_d, head_i = exact_rerank(db, q, order[:, :measured], measured, norms=norms)
    head = rescaled_shortlist(Retrieval(head_i, head_d), scales, exponent, measured)
    tail = np.full(order[:, measured:].shape, np.inf, np.float32)
    return Retrieval(
        np.concatenate([head.ranking, order[:, measured:]], axis=1),
        np.concatenate([head.distances, tail], axis=1),
    )


def signature_shortlist(
    database: np.ndarray,
    queries: np.ndarray,
    k: int,
    cfg: EvaluationConfig,
    scales: np.ndarray | None = None,
) -> Retrieval:
    """The nearest signatures by the configured index, at least `k` of them (all, if fewer);
    with the places' `scales`, the first `cfg.density_pool` re-ordered by `rescaled_shortlist`
    (by `rescaled_index_shortlist` where the index is approximate)."""
    pool = 0 if scales is None else cfg.density_pool
    n = min(max(k, pool), len(database))
    plan = None if scales is None else indexed_plan(database, cfg)
    if plan is not None:
        scaled = rescaled_index_shortlist(database, queries, plan, n, scales, cfg.density_exponent)
        if scaled is not None:
            return scaled
    dist, idx = knn_from_config(database, queries, n, cfg)
    first = Retrieval(idx, dist)
    if scales is None:
        return first
    return rescaled_shortlist(first, scales, cfg.density_exponent, pool)
