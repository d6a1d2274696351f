"""The shortlist scaled by each place's neighbourhood (the contextual dissimilarity measure of
Jégou et al., CVPR 2007, in its non-iterative form).

A query off the learned distribution (real radar, for a model trained on simulation) is nearest
to the places that are near everything, the hubs of the database's densest regions. Dividing the
distance to a place by the square root of its mean distance to its nearest other places asks a
place that resembles many others to be nearer before it counts as near.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from radar2lidar.config import EvaluationConfig
from radar2lidar.evaluation.knn import knn_from_config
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


def signature_shortlist(
    database: np.ndarray,
    queries: np.ndarray,
    k: int,
    cfg: EvaluationConfig,
    scales: np.ndarray | None = None,
) -> Retrieval:
    """The nearest signatures by the configured index, at least `k` of them (all, if fewer);
    with the places' `scales`, the first `cfg.density_pool` re-ordered by `rescaled_shortlist`."""
    pool = 0 if scales is None else cfg.density_pool
    dist, idx = knn_from_config(database, queries, min(max(k, pool), len(database)), cfg)
    first = Retrieval(idx, dist)
    if scales is None:
        return first
    return rescaled_shortlist(first, scales, cfg.density_exponent, pool)
