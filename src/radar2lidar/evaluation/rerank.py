"""Two-stage retrieval: the signature's nearest neighbours re-ranked by the learned embeddings.

The FFT-magnitude signature is rotation invariant because it throws away where things are, and
with that much of what tells places apart. The 40 x 120 embeddings keep it: re-ranking a short
candidate list by their circular cross-correlation over every sector shift is Scan Context's
shift search on learned features. The best shift is also a yaw estimate. A weighted Scan
Context distance of the same pairs can join the embeddings' (`ScanContextTerm`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft

from radar2lidar.evaluation.retrieval import Retrieval
from radar2lidar.geometry import wrap_angle


def unit_images(images: np.ndarray) -> np.ndarray:
    """Zero-mean, unit-norm images [N, R, S] in float32: the correlation becomes a cosine.
    Flat rows and an einsum norm: three times faster than axis-tuple reductions, and the
    re-rankings normalise every candidate of every query. float32, as the embeddings are:
    float64 made the shift search 1.5 times slower for distances that agree to 1e-7."""
    x = np.array(images, np.float32).reshape(len(images), -1)
    x -= x.mean(axis=1, keepdims=True)
    x /= np.maximum(np.sqrt(np.einsum("ij,ij->i", x, x)), 1e-12)[:, None]
    return x.reshape(np.shape(images))


def embedding_spectra(images: np.ndarray) -> np.ndarray:
    """complex64 [N, R, S // 2 + 1]: the rfft along sectors of `unit_images`, what
    `shift_search` correlates. A map that answers one query at a time makes its places' once, as
    it makes its index, instead of its candidates' for every query: they were half of a query's
    time among 100,000 places. Each row's is the same whatever the rows beside it. scipy's FFT
    keeps float32 (numpy's is float64)."""
    return scipy.fft.rfft(unit_images(images), axis=2)


def shift_search(
    query: np.ndarray,
    database: np.ndarray,
    candidates: np.ndarray,
    chunk: int = 64,
    spectra: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """For each query [Q, R, S] and each of its candidates [Q, K] in `database` [M, R, S]:
    (1 - the best normalised circular cross-correlation over the S sector shifts, that shift),
    both [Q, K]. Shift s compares query column c with candidate column c + s. With the
    database's `embedding_spectra`, the candidates' are gathered, not computed."""
    fq = np.conj(embedding_spectra(query))
    cand = np.asarray(candidates, np.int64)
    sectors = np.shape(query)[2]
    dist = np.empty(cand.shape, np.float64)
    shift = np.empty(cand.shape, np.int64)
    for s in range(0, len(fq), chunk):
        c = cand[s : s + chunk]  # only the candidates are normalised: the database can be large
        if spectra is None:
            fd = embedding_spectra(database[c.ravel()])
            fd = fd.reshape(*c.shape, *fd.shape[1:])  # [c, K, R, F]
        else:
            fd = spectra[c]
        corr = scipy.fft.irfft(np.einsum("crf,ckrf->ckf", fq[s : s + chunk], fd), n=sectors)
        shift[s : s + chunk] = corr.argmax(axis=2)
        dist[s : s + chunk] = 1.0 - corr.max(axis=2)
    return dist, shift


@dataclass(frozen=True)
class ScanContextTerm:
    """Scan Context's distance between the queries' and the candidates' polar images, weighted,
    added to the embeddings' distance by a re-ranking (`evaluation.rerank_scan_context_weight`).
    Among many wrong places Scan Context keeps places the embeddings lose (issue 22), and on a
    shortlist it costs little."""

    query: np.ndarray  # [Q, R, S] the queries' polar images (the re-ranked queries, in order)
    database: np.ndarray  # [M, R, S] the database's
    weight: float
    spectra: tuple[np.ndarray, np.ndarray] | None = None  # the database's, `column_spectra`

    def distances(self, candidates: np.ndarray) -> np.ndarray:
        """float64 [Q, K]: the weighted Scan Context distance of each query to its candidates."""
        from radar2lidar.baselines.scan_context import sc_distance_candidates  # lazy: imports torch

        dist, _ = sc_distance_candidates(
            self.query, self.database, candidates, spectra=self.spectra
        )
        return self.weight * dist.astype(np.float64)


def rerank_distances(
    query_embeddings: np.ndarray,
    db_embeddings: np.ndarray,
    candidates: np.ndarray,
    scan_context: ScanContextTerm | None = None,
    spectra: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """What a re-ranking orders its candidates [Q, K] by: the embeddings' shift-search distance,
    plus `scan_context`'s when given, and the embeddings' best shift (the yaw), both [Q, K].
    `spectra`: the database's `embedding_spectra`, made once (the same distances, faster)."""
    dist, shift = shift_search(query_embeddings, db_embeddings, candidates, spectra=spectra)
    if scan_context is not None and scan_context.weight > 0:
        dist = dist + scan_context.distances(candidates)
    return dist, shift


def shift_to_yaw(shift: np.ndarray, sectors: int) -> np.ndarray:
    """Query yaw minus candidate yaw (radians, in [-pi, pi)) from the best sector shift.

    Sectors run clockwise from forward, so a query turned left by d (yaw + d) sees the scene
    d later in its sectors: column c of the query is column c - d of the candidate, shift -d.
    """
    return wrap_angle(-np.asarray(shift, np.float64) * 2.0 * np.pi / sectors)


def rerank(
    first: Retrieval,
    query_embeddings: np.ndarray,
    db_embeddings: np.ndarray,
    candidates: int,
    scan_context: ScanContextTerm | None = None,
    spectra: np.ndarray | None = None,
) -> Retrieval:
    """The first `candidates` frames of `first` re-ordered by embedding shift search (and
    `scan_context`, see `rerank_distances`); the rest of its ranking keeps its order behind
    them. The re-ranked pairs are what PR scores."""
    k = min(candidates, first.ranking.shape[1])
    cand = first.ranking[:, :k]
    dist, shift = rerank_distances(query_embeddings, db_embeddings, cand, scan_context, spectra)
    order = np.argsort(dist, axis=1, kind="stable")
    ranked = np.take_along_axis(cand, order, 1)
    ranked_dist = np.take_along_axis(dist, order, 1).astype(np.float32)
    ranking = np.concatenate([ranked, first.ranking[:, k:]], axis=1)
    # behind the re-ranked head, the signature order, scored worse than any re-ranked pair
    tail = np.full(first.ranking[:, k:].shape, np.inf, np.float32)
    yaw = shift_to_yaw(np.take_along_axis(shift, order, 1)[:, 0], query_embeddings.shape[2])
    return Retrieval(
        ranking,
        np.concatenate([ranked_dist, tail], axis=1),
        top_similarity=-ranked_dist,
        top_index=ranked,
        yaw=yaw,
    )
