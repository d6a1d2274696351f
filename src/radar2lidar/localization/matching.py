"""Stages 1 and 2: which database place a scan shows, and its yaw relative to that place.

Queries are compared with database frames by the circular cross-correlation of their polar
features (learned embeddings, or scan contexts) over every sector shift, computed through the
FFT with the database's spectra taken once. The best shift is the yaw; a parabola through the
correlation peak and its two neighbours places it to a fraction of a sector.
"""

from __future__ import annotations

import numpy as np


def unit_spectra(images: np.ndarray) -> np.ndarray:
    """rfft along sectors of zero-mean, unit-norm images [N, R, S]: the correlation of two such
    images at a shift is their cosine at that shift."""
    x = np.asarray(images, np.float64)
    x = x - x.mean(axis=(1, 2), keepdims=True)
    x /= np.maximum(np.linalg.norm(x.reshape(len(x), -1), axis=1), 1e-12)[:, None, None]
    return np.fft.rfft(x, axis=2)


def _peak(corr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(best correlation, sub-sector shift) along the last axis (circular), by a parabola."""
    s = corr.shape[-1]
    best = corr.argmax(axis=-1)
    y0 = np.take_along_axis(corr, best[..., None], -1)[..., 0]
    ym = np.take_along_axis(corr, ((best - 1) % s)[..., None], -1)[..., 0]
    yp = np.take_along_axis(corr, ((best + 1) % s)[..., None], -1)[..., 0]
    curve = ym - 2.0 * y0 + yp
    safe = np.where(curve < 0, curve, -1.0)
    delta = np.where(curve < 0, np.clip(0.5 * (ym - yp) / safe, -0.5, 0.5), 0.0)
    return y0, best + delta


def correlate(
    query: np.ndarray,
    db_spectra: np.ndarray,
    sectors: int,
    candidates: np.ndarray | None = None,
    chunk: int = 32,
) -> tuple[np.ndarray, np.ndarray]:
    """(1 - best correlation, sub-sector shift) of each query [Q, R, S] against its candidates
    [Q, K] of the database (spectra from `unit_spectra`), or against every frame when
    `candidates` is None; both [Q, K] (or [Q, M]). Shift s compares query column c with
    database column c + s, as `evaluation.rerank.shift_search` does."""
    fq = np.conj(unit_spectra(query))
    n = db_spectra.shape[0] if candidates is None else candidates.shape[1]
    dist = np.empty((len(fq), n), np.float64)
    shift = np.empty((len(fq), n), np.float64)
    for s in range(0, len(fq), chunk):
        q = fq[s : s + chunk]
        if candidates is None:  # one complex matrix product per frequency: [F, c, R] @ [F, R, M]
            prod = np.matmul(q.transpose(2, 0, 1), db_spectra.transpose(2, 1, 0)).transpose(1, 2, 0)
        else:
            prod = np.einsum("crf,ckrf->ckf", q, db_spectra[candidates[s : s + chunk]])
        best, sub = _peak(np.fft.irfft(prod, n=sectors, axis=2))
        dist[s : s + chunk], shift[s : s + chunk] = 1.0 - best, sub
    return dist, shift
