"""Scan Context (Kim & Kim 2018; radar form of MulRan) as the non-learned baseline.

Distance between two scan contexts = 1 - max over the column shifts s of the mean cosine
similarity of the columns non-zero in both (column c of the query against column c+s of the
candidate). Every shift is computed at once: both the summed column cosines and the count of
shared non-zero columns are circular cross-correlations along the sector axis, so one FFT, one
batched complex product per frequency and one inverse FFT give all S shifts for many pairs.
Top-1 retrieval takes candidates from a KD-tree over ring keys (row means), as the paper does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft
import torch
from scipy.spatial import cKDTree

from radar2lidar.device import pick_device


def _check(sc: np.ndarray, name: str) -> np.ndarray:
    sc = np.asarray(sc)
    if sc.ndim != 3:
        raise ValueError(f"{name} must be [N, rings, sectors], got shape {sc.shape}")
    return sc


def ring_key(sc: np.ndarray) -> np.ndarray:
    """Rotation-invariant ring key: the mean of each ring (row) [N, R]."""
    return _check(sc, "scan contexts").astype(np.float32).mean(axis=2)


def _spectra(sc: np.ndarray, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """rfft along sectors of unit-norm columns [N, R, K] and of the non-zero column mask [N, K]."""
    x = torch.as_tensor(np.asarray(sc, np.float32), device=device)
    norm = x.square().sum(dim=1, keepdim=True).sqrt()  # [N, 1, S]; x.norm(dim=1) is slower
    mask = (norm > 0).to(x.dtype)
    unit = x / norm.clamp_min(1e-12) * mask
    return torch.fft.rfft(unit, dim=-1), torch.fft.rfft(mask[:, 0], dim=-1)


def _best_over_shifts(corr: torch.Tensor, count: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    # Where no column is shared every product is zero, so corr is 0 up to FFT round-off and
    # clamping the integer count at 0.5 gives similarity 0 there (as the loop does) without a mask.
    best, shift = (corr / count.clamp_min(0.5)).max(dim=-1)
    return 1.0 - best, shift


def sc_distance_pairs(
    a: np.ndarray, b: np.ndarray, device: str | torch.device | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Distance and best shift for matched pairs a[p] vs b[p] ([P, R, S] each) -> [P], [P]."""
    a, b = _check(a, "a"), _check(b, "b")
    if a.shape != b.shape:
        raise ValueError(f"paired scan contexts differ in shape: {a.shape} vs {b.shape}")
    dev, sectors = pick_device(device), a.shape[2]
    fa, ma = _spectra(a, dev)
    fb, mb = _spectra(b, dev)
    corr = torch.fft.irfft((fa.conj() * fb).sum(dim=1), n=sectors, dim=-1)
    count = torch.fft.irfft(ma.conj() * mb, n=sectors, dim=-1)
    dist, shift = _best_over_shifts(corr, count)
    return dist.cpu().numpy(), shift.cpu().numpy()


def _matrix_chunks(query: np.ndarray, database: np.ndarray, device, budget_bytes: float):
    """Yield (start, distances [c, M] tensor, shifts [c, M]) over query chunks."""
    query, database = _check(query, "query"), _check(database, "database")
    if query.shape[1:] != database.shape[1:]:
        raise ValueError(f"query {query.shape[1:]} and database {database.shape[1:]} differ")
    dev, sectors = pick_device(device), query.shape[2]
    fd, md = _spectra(database, dev)  # [M, R, K], [M, K]
    # conj(a) * b summed over rings, as two real batched products per frequency (much faster
    # than a complex bmm on CPU): Re = ar.br + ai.bi, Im = ar.bi - ai.br.
    fd_k = fd.permute(2, 1, 0)  # [K, R, M]
    d_re = torch.cat([fd_k.real, fd_k.imag], dim=1).contiguous()  # [K, 2R, M]
    d_im = torch.cat([fd_k.imag, fd_k.real], dim=1).contiguous()
    md_k = md.t().contiguous()[:, None, :]  # [K, 1, M]
    n_db, n_freq = len(database), fd.shape[2]
    per_query = n_db * (n_freq * 16 + sectors * 12)  # complex products + real shifts
    chunk = int(max(1, min(len(query), budget_bytes // max(per_query, 1))))
    for s in range(0, len(query), chunk):
        fq, mq = _spectra(query[s : s + chunk], dev)
        q = fq.permute(2, 0, 1)  # [K, c, R]
        q_re = torch.cat([q.real, q.imag], dim=2)
        q_im = torch.cat([q.real, -q.imag], dim=2)
        corr_f = torch.complex(torch.bmm(q_re, d_re), torch.bmm(q_im, d_im))  # [K, c, M]
        count_f = torch.bmm(mq.conj().t()[:, :, None], md_k)  # [K, c, M]
        corr = torch.fft.irfft(corr_f.permute(1, 2, 0), n=sectors, dim=-1)
        count = torch.fft.irfft(count_f.permute(1, 2, 0), n=sectors, dim=-1)
        dist, shift = _best_over_shifts(corr, count)
        yield s, dist, shift


def sc_distance_matrix(
    query: np.ndarray,
    database: np.ndarray,
    *,
    device: str | torch.device | None = None,
    budget_bytes: float = 256e6,
) -> np.ndarray:
    """All-pairs Scan Context distance [Q, M] float32, computed in query chunks."""
    out = np.empty((len(query), len(database)), np.float32)
    for s, dist, _ in _matrix_chunks(query, database, device, budget_bytes):
        out[s : s + len(dist)] = dist.cpu().numpy()
    return out


def sc_distance_rows(
    query: np.ndarray,
    database: np.ndarray,
    *,
    device: str | torch.device | None = None,
    budget_bytes: float = 256e6,
):
    """Yield (start, distances [c, M] float32) over query chunks: the matrix without holding it."""
    for s, dist, _ in _matrix_chunks(query, database, device, budget_bytes):
        yield s, dist.cpu().numpy()


def sc_distance_topk(
    query: np.ndarray,
    database: np.ndarray,
    k: int,
    *,
    device: str | torch.device | None = None,
    budget_bytes: float = 256e6,
) -> tuple[np.ndarray, np.ndarray]:
    """The k smallest all-pairs distances per query without the full matrix: ([Q,k], [Q,k])."""
    k = max(1, min(int(k), len(database)))
    dist_out = np.empty((len(query), k), np.float32)
    idx_out = np.empty((len(query), k), np.int64)
    for s, dist, _ in _matrix_chunks(query, database, device, budget_bytes):
        d, i = torch.topk(dist, k, dim=1, largest=False, sorted=True)
        dist_out[s : s + len(d)], idx_out[s : s + len(d)] = d.cpu().numpy(), i.cpu().numpy()
    return dist_out, idx_out


def candidate_count(database_size: int, fraction: float) -> int:
    """Ring-key candidates per query: `fraction` of the database, at least one."""
    return max(1, min(database_size, int(round(fraction * database_size))))


@dataclass
class ScanContextRetrieval:
    candidates: np.ndarray  # [Q, C] ring-key candidates ordered by Scan Context distance
    distances: np.ndarray  # [Q, C] their distances
    shifts: np.ndarray  # [Q, C] best column shift of each

    @property
    def top1(self) -> np.ndarray:
        return self.candidates[:, 0]


def column_spectra(sc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`_spectra` in numpy and float32 scipy FFTs, for the candidates' path (and a map's, made
    once for `sc_distance_candidates`: each row's is the same to the bit)."""
    x = np.asarray(sc, np.float32)
    norm = np.sqrt(np.einsum("nrs,nrs->ns", x, x))[:, None, :]  # zero columns stay zero
    unit = x / np.maximum(norm, 1e-12)
    return scipy.fft.rfft(unit, axis=-1), scipy.fft.rfft((norm[:, 0] > 0).astype(np.float32))


def sc_distance_candidates(
    query: np.ndarray,
    database: np.ndarray,
    candidates: np.ndarray,
    *,
    budget_bytes: float = 256e6,
    spectra: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Distance and best shift of each query to its candidates [Q, C] -> ([Q, C], [Q, C]).

    Only candidates' spectra are computed, each once however many queries list it, so a
    shortlist costs the same in a database of any size. numpy, not torch: a shortlist is a few
    small arrays, where torch's thread pool and numpy's BLAS threads, which the re-rankings
    around it use, fight over the cores: Joint + exhaustive re-rank at 30,000 places took
    24-60 ms a query with this in torch, 9-10 ms in numpy, 6 ms without it. With the whole
    database's `column_spectra`, the candidates' are gathered, not computed.
    """
    query, database = _check(query, "query"), _check(database, "database")
    candidates = np.asarray(candidates, np.int64).reshape(len(query), -1)
    sectors = query.shape[2]
    listed, rows = np.unique(candidates, return_inverse=True)
    rows = rows.reshape(candidates.shape)
    fq, mq = column_spectra(query)
    fd, md = (
        column_spectra(database[listed]) if spectra is None else (part[listed] for part in spectra)
    )
    per_query = candidates.shape[1] * fd.shape[1] * fd.shape[2] * 8 * 2
    chunk = int(max(1, budget_bytes // max(per_query, 1)))
    dist = np.empty(candidates.shape, np.float32)
    shift = np.empty(candidates.shape, np.int64)
    for s in range(0, len(query), chunk):
        c = rows[s : s + chunk]
        corr = scipy.fft.irfft((fq[s : s + chunk, None].conj() * fd[c]).sum(axis=2), n=sectors)
        count = scipy.fft.irfft(mq[s : s + chunk, None].conj() * md[c], n=sectors)
        sim = corr / np.maximum(count, 0.5)  # as `_best_over_shifts`
        dist[s : s + len(c)], shift[s : s + len(c)] = 1.0 - sim.max(axis=-1), sim.argmax(axis=-1)
    return dist, shift


def scan_context_retrieve(
    query: np.ndarray, database: np.ndarray, candidate_fraction: float = 0.01
) -> ScanContextRetrieval:
    """Two-stage retrieval: ring-key KD-tree candidates, re-ranked by Scan Context distance."""
    query, database = _check(query, "query"), _check(database, "database")
    c = candidate_count(len(database), candidate_fraction)
    _, cand = cKDTree(ring_key(database)).query(ring_key(query), k=c)
    cand = np.asarray(cand, np.int64).reshape(len(query), c)
    dist, shift = sc_distance_candidates(query, database, cand)
    order = np.argsort(dist, axis=1, kind="stable")
    take = lambda a: np.take_along_axis(a, order, axis=1)  # noqa: E731
    return ScanContextRetrieval(take(cand), take(dist), take(shift))


def sc_distance_naive(a: np.ndarray, b: np.ndarray) -> tuple[float, int]:
    """Reference: the per-shift Python loop of the original Scan Context (for tests, benchmarks)."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    sectors = a.shape[1]
    best, best_shift = -np.inf, 0
    for s in range(sectors):
        bs = np.roll(b, -s, axis=1)  # bs[:, c] = b[:, c + s]
        na, nb = np.linalg.norm(a, axis=0), np.linalg.norm(bs, axis=0)
        both = (na > 0) & (nb > 0)
        if both.any():
            cos = (a[:, both] * bs[:, both]).sum(0) / (na[both] * nb[both])
            sim = float(cos.mean())
        else:
            sim = 0.0
        if sim > best:
            best, best_shift = sim, s
    return 1.0 - best, best_shift
