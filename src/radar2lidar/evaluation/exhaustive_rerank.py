"""Joint + exhaustive re-rank: every database frame shift-searched on the embeddings' lowest
azimuth frequencies, then the best candidates on all of them.

Re-ranking the signature's first 100 frames fails at scale when the signature ranks the true
place lower than that, which real radar among wrong places does (issue 22: rank 313 at 2,100
places). The embeddings' shift search over every frame keeps the place, but costs 120 shifts of
a 4,800-value correlation per frame. Its first stage here keeps only the `frequencies` lowest
rfft bins along the sectors, and of the 40 rings' spectra at each bin only their principal
components: one complex matrix product per bin ranks every frame by its low-pass correlation
peak, read at 2 x `frequencies` shifts. The `candidates` best (evaluation.exhaustive_candidates)
are then shift-searched in full, as Joint + re-rank does with the signature's.

A strict bound was tried first: the inner product of per-ring amplitude spectra bounds the
correlation at every shift, so a search in bound order can stop early and stay exact. On the
shipped model's embeddings it is 0.26-0.36 above the true peak, and pruned nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft

from radar2lidar.evaluation.rerank import (
    ScanContextTerm,
    rerank_distances,
    shift_to_yaw,
    unit_images,
)
from radar2lidar.evaluation.retrieval import Retrieval

COARSE_FREQUENCIES = 8  # chosen on simulated radar by a rule: benchmarks/exhaustive_rerank.py
COARSE_COMPONENTS = 16  # ring components kept per frequency, chosen by the same rule
COARSE_VALUES = 2**24  # complex products held at once by the first stage (128 MB)


def ring_spectra(embeddings: np.ndarray, frequencies: int, chunk: int = 4096) -> np.ndarray:
    """complex64 [F, R, M]: the lowest `frequencies` rfft bins along the sectors of each
    zero-mean, unit-norm embedding [M, R, S], laid out for one matrix product per bin."""
    m, rings, _ = embeddings.shape
    out = np.empty((frequencies, rings, m), np.complex64)
    for s in range(0, m, chunk):  # unit_images copies: a large database goes in chunks
        f = scipy.fft.rfft(unit_images(embeddings[s : s + chunk]), axis=2)[:, :, :frequencies]
        out[:, :, s : s + chunk] = f.transpose(2, 1, 0)
    return out


@dataclass
class CoarseIndex:
    """The database side of the coarse stage: per frequency, the rings' spectra projected on
    the `components` principal directions of the database's own (complex PCA over rings, as
    FAISS's PCA is learned from the vectors it indexes). The first stage reads every byte of it
    per query, so its size is the stage's cost: 16 of 40 rings' components keep 1,024 bytes a
    place."""

    spectra: np.ndarray  # complex64 [F, P, M]
    basis: np.ndarray  # complex64 [F, R, P]

    def __len__(self) -> int:
        return self.spectra.shape[2]

    @property
    def nbytes(self) -> int:
        return self.spectra.nbytes + self.basis.nbytes

    def head(self, n: int) -> CoarseIndex:
        """The index of the first `n` places (the same directions)."""
        return CoarseIndex(self.spectra[:, :, :n], self.basis)

    def scores(self, query_embeddings: np.ndarray) -> np.ndarray:
        """float32 [Q, M]: each query's low-pass circular correlation peak with every place
        at 2 x F shifts."""
        freqs, _, m = self.spectra.shape
        q = np.conj(ring_spectra(query_embeddings, freqs)).transpose(0, 2, 1) @ self.basis
        synthesis = _synthesis(freqs)
        out = np.empty((q.shape[1], m), np.float32)
        step = max(1, COARSE_VALUES // (m * freqs))
        for s in range(0, q.shape[1], step):
            block = np.ascontiguousarray(q[:, s : s + step])
            prod = np.matmul(block, self.spectra)  # [F, c, M]
            parts = np.concatenate([prod.real, prod.imag]).reshape(2 * freqs, -1)
            out[s : s + step] = (synthesis @ parts).max(axis=0).reshape(-1, m)
        return out


def _synthesis(frequencies: int) -> np.ndarray:
    """float32 [2F, 2F]: real and imaginary parts of F rfft bins to the signal at 2F shifts, as
    an inverse rfft does (one small matrix product instead of a transpose and an FFT per pair)."""
    shifts = 2 * frequencies
    phase = 2 * np.pi * np.outer(np.arange(frequencies), np.arange(shifts)) / shifts
    weight = np.where(np.arange(frequencies) == 0, 1.0, 2.0)[:, None] / shifts
    return np.concatenate([weight * np.cos(phase), -weight * np.sin(phase)]).T.astype(np.float32)


def coarse_index(
    embeddings: np.ndarray,
    frequencies: int = COARSE_FREQUENCIES,
    components: int = COARSE_COMPONENTS,
) -> CoarseIndex:
    """The coarse stage's index of database embeddings [M, R, S]."""
    spectra = ring_spectra(embeddings, frequencies)
    components = min(components, spectra.shape[1])
    basis = np.empty((frequencies, spectra.shape[1], components), np.complex64)
    for k, ring in enumerate(spectra):
        _, vectors = np.linalg.eigh(ring @ ring.conj().T)  # ascending eigenvalues
        basis[k] = vectors[:, ::-1][:, :components]
    projected = np.conj(basis).transpose(0, 2, 1) @ spectra  # [F, P, M]
    return CoarseIndex(projected.astype(np.complex64), basis)


def exhaustive_rerank(
    query_embeddings: np.ndarray,
    db_embeddings: np.ndarray,
    ranking_length: int,
    *,
    candidates: int,
    index: CoarseIndex | None = None,
    scan_context: ScanContextTerm | None = None,
) -> Retrieval:
    """Every query [Q, R, S] against every database embedding [M, R, S]: the `candidates` best
    by the coarse stage, re-ordered by the full shift search, then the rest in coarse order, up
    to `ranking_length` (or `candidates`, if longer). `index` (from `coarse_index`) saves
    rebuilding the database's; `scan_context` joins the full search's distance (see
    `rerank.rerank_distances`). The re-ranked pairs are what PR scores."""
    if index is None:
        index = coarse_index(db_embeddings)
    scores = index.scores(query_embeddings)
    m = scores.shape[1]
    k = min(candidates, m)
    length = max(min(ranking_length, m), k)
    if length < m:
        part = np.argpartition(-scores, length - 1, axis=1)[:, :length]
    else:
        part = np.broadcast_to(np.arange(m), scores.shape)
    order = np.take_along_axis(part, np.argsort(-np.take_along_axis(scores, part, 1), 1), 1)
    dist, shift = rerank_distances(query_embeddings, db_embeddings, order[:, :k], scan_context)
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
