"""Joint + exhaustive re-rank: every database frame shift-searched on the embeddings' lowest
azimuth frequencies, then the best candidates on all of them.

Re-ranking the signature's first 100 frames fails at scale when the signature ranks the true
place lower than that, which real radar among wrong places does (issue 22: rank 313 at 2,100
places). The embeddings' shift search over every frame keeps the place, but costs 120 shifts of
a 4,800-value correlation per frame. Its first stage here keeps only the `frequencies` lowest
rfft bins along the sectors: one complex matrix product per bin ranks every frame by its
low-pass correlation peak, read at 2 x `frequencies` shifts. The `candidates` best are then
shift-searched in full, as Joint + re-rank does with the signature's.

A strict bound was tried first: the inner product of per-ring amplitude spectra bounds the
correlation at every shift, so a search in bound order can stop early and stay exact. On the
shipped model's embeddings it is 0.26-0.36 above the true peak, and pruned nothing.
"""

from __future__ import annotations

import numpy as np

from radar2lidar.evaluation.rerank import shift_search, shift_to_yaw, unit_images
from radar2lidar.evaluation.retrieval import Retrieval

COARSE_FREQUENCIES = 16  # chosen on simulation: benchmarks/exhaustive_rerank.py
COARSE_VALUES = 2**24  # complex products held at once by the first stage (128 MB)


def coarse_spectra(
    embeddings: np.ndarray, frequencies: int = COARSE_FREQUENCIES, chunk: int = 4096
) -> np.ndarray:
    """complex64 [F, R, M]: the lowest `frequencies` rfft bins along the sectors of each
    zero-mean, unit-norm embedding [M, R, S], laid out for one matrix product per bin."""
    m, rings, _ = embeddings.shape
    out = np.empty((frequencies, rings, m), np.complex64)
    for s in range(0, m, chunk):  # unit_images is float64: a large database goes in chunks
        f = np.fft.rfft(unit_images(embeddings[s : s + chunk]), axis=2)[:, :, :frequencies]
        out[:, :, s : s + chunk] = f.transpose(2, 1, 0)
    return out


def coarse_scores(query_embeddings: np.ndarray, db_spectra: np.ndarray) -> np.ndarray:
    """float32 [Q, M]: each query's low-pass circular correlation peak with every frame (up to
    a constant factor, which ranking ignores)."""
    freqs, _, m = db_spectra.shape
    q = np.conj(coarse_spectra(query_embeddings, freqs)).transpose(0, 2, 1)  # [F, Q, R]
    out = np.empty((q.shape[1], m), np.float32)
    step = max(1, COARSE_VALUES // (m * freqs))
    for s in range(0, q.shape[1], step):
        prod = np.matmul(q[:, s : s + step], db_spectra)  # [F, c, M]
        corr = np.fft.irfft(prod.transpose(1, 2, 0), n=2 * freqs, axis=2)
        out[s : s + step] = corr.max(axis=2)
    return out


def exhaustive_rerank(
    query_embeddings: np.ndarray,
    db_embeddings: np.ndarray,
    ranking_length: int,
    *,
    candidates: int = 100,
    db_spectra: np.ndarray | None = None,
) -> Retrieval:
    """Every query [Q, R, S] against every database embedding [M, R, S]: the `candidates` best
    by the coarse stage, re-ordered by the full shift search, then the rest in coarse order, up
    to `ranking_length` (or `candidates`, if longer). `db_spectra` (from `coarse_spectra`) saves
    recomputing the database's. The re-ranked pairs are what PR scores."""
    if db_spectra is None:
        db_spectra = coarse_spectra(db_embeddings)
    scores = coarse_scores(query_embeddings, db_spectra)
    m = scores.shape[1]
    k, length = min(candidates, m), max(min(ranking_length, m), min(candidates, m))
    if length < m:
        part = np.argpartition(-scores, length - 1, axis=1)[:, :length]
    else:
        part = np.broadcast_to(np.arange(m), scores.shape)
    order = np.take_along_axis(part, np.argsort(-np.take_along_axis(scores, part, 1), 1), 1)
    dist, shift = shift_search(query_embeddings, db_embeddings, order[:, :k])
    best = np.argsort(dist, axis=1, kind="stable")
    head = np.take_along_axis(order[:, :k], best, 1)
    head_dist = np.take_along_axis(dist, best, 1).astype(np.float32)
    # behind the re-ranked head, the coarse order, scored worse than any re-ranked pair
    tail = np.full((len(order), order.shape[1] - k), np.inf, np.float32)
    yaw = shift_to_yaw(np.take_along_axis(shift, best[:, :1], 1)[:, 0], db_embeddings.shape[2])
    return Retrieval(
        np.concatenate([head, order[:, k:]], axis=1),
        np.concatenate([head_dist, tail], axis=1),
        top_similarity=-head_dist,
        top_index=head,
        yaw=yaw,
    )
