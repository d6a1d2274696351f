"""Retrieval at map scale: the FAISS index chosen by database size, searched without copying the
database.

Up to `FLAT_MAX_PLACES` places the search is exact over the raw vectors (`faiss.knn`: no index,
no copy). Above it, the vectors are projected on their `pca` principal axes (signatures are
low-frequency FFT magnitudes: most of their variance lies in few directions) and IVF-PQ holds
only `pq_m`-byte codes of each place (asked for, HNSW holds a graph over the projections: 8x
smaller than the bank, slow to build); the shortlist is re-ranked with exact distances
gathered from the raw vectors. Recall@1 is then that
of exact search whenever the true neighbour makes the shortlist, and a memory-mapped bank
(4 GB at a million 1,024-value signatures) stays on disk, paged in as needed: FAISS's own
IndexRefineFlat would copy it into the index.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from collections.abc import Callable
from typing import Literal

import numpy as np

AnnKind = Literal["flat", "ivfpq", "hnsw"]
FLAT_MAX_PLACES = 50_000  # exact search at 2 cores stays a few ms a query up to here
ADD_CHUNK = 65_536  # rows read from the bank at a time while adding
PROBE_DIVISOR = 1  # one IVF cell in this many is probed per query (chosen on simulated radar)


@dataclasses.dataclass(frozen=True)
class IndexPlan:
    """Everything that shapes an index and its search (`built_by` for the index alone)."""

    kind: AnnKind
    nlist: int = 0  # IVF cells
    nprobe: int = 0  # IVF cells visited per query
    pca: int = 0  # principal axes kept before quantising (0: none)
    pq_m: int = 0  # PQ sub-vectors of 4 bits (pq_m / 2 bytes per place)
    shortlist: int = 0  # candidates re-ranked exactly per query
    train_size: int = 0  # places the quantisers are trained on
    hnsw_m: int = 32  # HNSW graph degree
    ef_search: int = 0  # HNSW search breadth
    seed: int = 0

    def built_by(self) -> IndexPlan:
        """This plan without what only the search reads (probes, shortlist, HNSW breadth): what
        a built index depends on, so a cache keyed by it serves a search of any probes."""
        return dataclasses.replace(self, nprobe=0, shortlist=0, ef_search=0)

    def factory(self, dim: int) -> str:
        """The `faiss.index_factory` string of this plan."""
        pca = f"PCAR{self.pca}," if 0 < self.pca < dim else ""
        if self.kind == "ivfpq":  # 4-bit fast-scan codes of the residuals: SIMD scanning
            return f"{pca}IVF{self.nlist},PQ{self.pq_m}x4fsr"
        if self.kind == "hnsw":  # the graph over the projections (PQ graphs build for hours)
            return f"{pca}HNSW{self.hnsw_m}"
        raise ValueError(f"a {self.kind!r} plan has no index")


def plan_index(n: int, dim: int, **overrides) -> IndexPlan:
    """The plan for `n` places of `dim` values; any field can be overridden by name (None: keep).

    IVF cells grow as 2 sqrt(n) (a power of two): training and adding cost ~n^1.5 flops in the
    `pca` dimensions, minutes at a million places on 2 cores. Every cell is probed
    (`PROBE_DIVISOR`): queries from the other sensor lie far from their places, and on the
    shipped model's own signatures one cell in 8 lost a fifth of the simulated true places at
    100,000 (`benchmarks/index_probes.py`, docs/benchmarks.md). So scanning is the cost, hence
    FAISS's fast-scan codes: 4 bits per 2 of the 128 principal axes, scanned with SIMD. 128
    candidates are re-ranked exactly.
    """
    overrides = {k: v for k, v in overrides.items() if v is not None}
    unknown = set(overrides) - {f.name for f in dataclasses.fields(IndexPlan)}
    if unknown:
        raise ValueError(f"unknown index settings {sorted(unknown)}")
    kind = overrides.pop("kind", "flat" if n <= FLAT_MAX_PLACES else "ivfpq")
    if kind == "flat":
        return IndexPlan("flat", **overrides)
    if kind not in ("ivfpq", "hnsw"):
        raise ValueError(f"unknown index kind {kind!r}; use flat, ivfpq or hnsw")
    nlist = overrides.pop("nlist", 2 ** max(0, round(math.log2(2 * math.sqrt(max(n, 1))))))
    pca = min(overrides.pop("pca", 128), dim)
    pq_m = overrides.pop("pq_m", max(1, (pca or dim) // 2))
    if (pca or dim) % pq_m:
        raise ValueError(f"pq_m = {pq_m} does not divide the {pca or dim} quantised dimensions")
    defaults = {
        "nprobe": max(1, min(nlist, max(8, nlist // PROBE_DIVISOR))),
        "shortlist": 128,
        "train_size": min(n, max(64 * nlist, 256 * 64)),  # FAISS wants >= 39 per centroid
        "ef_search": 128,
    }
    return IndexPlan(kind, nlist=nlist, pca=pca, pq_m=pq_m, **{**defaults, **overrides})


def build_index(vectors: np.ndarray, plan: IndexPlan, log: Callable[[str], None] | None = None):
    """A trained FAISS index of `vectors` ([N, D] float32, typically a memmap) for `plan`, with
    the plan's search settings, or None for "flat". Trained on a random sample and filled in
    chunks: never a full copy."""
    import faiss

    if plan.kind == "flat":
        return None
    n, dim = vectors.shape
    index = faiss.index_factory(dim, plan.factory(dim))
    rng = np.random.default_rng(plan.seed)
    sample = np.sort(rng.choice(n, size=min(n, plan.train_size), replace=False))
    if plan.kind == "ivfpq":
        ivf = faiss.downcast_index(faiss.extract_index_ivf(index))
        ivf.cp.seed = plan.seed
        ivf.cp.min_points_per_centroid = 1  # small maps: train without the warning
        ivf.cp.max_points_per_centroid = max(256, -(-len(sample) // plan.nlist))
    if log:
        log(f"training {plan.factory(dim)} on {len(sample):,} of {n:,} places")
    index.train(np.ascontiguousarray(vectors[sample], dtype=np.float32))
    for start in range(0, n, ADD_CHUNK):
        index.add(np.ascontiguousarray(vectors[start : start + ADD_CHUNK], dtype=np.float32))
    set_search_params(index, plan)  # FAISS's default probes 1 IVF cell of the plan's hundreds
    return index


def set_search_params(index, plan: IndexPlan) -> None:
    """The query-time settings of `plan` on `index` (they are not part of the saved file)."""
    import faiss

    space = faiss.ParameterSpace()  # reaches through the PCA wrapper
    if plan.kind == "ivfpq":
        space.set_index_parameter(index, "nprobe", min(plan.nprobe, plan.nlist))
    elif plan.kind == "hnsw":
        space.set_index_parameter(index, "efSearch", max(plan.ef_search, plan.shortlist))


RERANK_BLOCK_BYTES = 256 * 2**20  # candidate rows gathered at once by `exact_rerank`


def row_norms(vectors: np.ndarray) -> np.ndarray:
    """[N] the rows' squared norms, read ADD_CHUNK rows at a time: bit for bit what
    `exact_rerank` computes from a gathered row (numpy's einsum sums each row alone), so a
    table of them spares the re-rank of a long shortlist one pass over its rows."""
    parts = [vectors[s : s + ADD_CHUNK] for s in range(0, len(vectors), ADD_CHUNK)]
    return np.concatenate([np.einsum("ij,ij->i", p, p) for p in parts])


def exact_rerank(
    vectors: np.ndarray,
    queries: np.ndarray,
    candidates: np.ndarray,
    k: int,
    block_bytes: int = RERANK_BLOCK_BYTES,
    norms: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The k nearest of each query's `candidates` ([Q, S] rows of `vectors`, -1 = none) by exact
    Euclidean distance, read row by row from `vectors`: (distances [Q, k], indices [Q, k]).
    Queries go in blocks whose gathered rows fit `block_bytes`: a full ranking of 100,000
    places gathers 400 MB of rows a query. `norms` (`row_norms(vectors)`) changes no bit of
    the answer, only its time."""
    q_n, s = candidates.shape
    k = min(k, s)
    chunk = max(1, min(64, block_bytes // max(1, s * vectors.shape[1] * vectors.itemsize)))
    dist = np.full((q_n, k), np.inf, np.float32)
    idx = np.full((q_n, k), -1, np.int64)
    for lo in range(0, q_n, chunk):
        cand = candidates[lo : lo + chunk]
        valid = cand >= 0
        safe = np.where(valid, cand, 0)
        rows = vectors[safe.ravel()].reshape(*cand.shape, -1)
        qc = queries[lo : lo + chunk]
        rr = np.einsum("qsd,qsd->qs", rows, rows) if norms is None else norms[safe]
        d2 = rr - 2 * np.einsum("qsd,qd->qs", rows, qc)
        d2 = np.where(valid, np.maximum(d2 + np.einsum("qd,qd->q", qc, qc)[:, None], 0), np.inf)
        order = np.argsort(d2, axis=1, kind="stable")[:, :k]
        dist[lo : lo + chunk] = np.sqrt(np.take_along_axis(d2, order, axis=1))
        idx[lo : lo + chunk] = np.where(
            np.isfinite(dist[lo : lo + chunk]), np.take_along_axis(cand, order, axis=1), -1
        )
    return dist, idx


def ann_search(
    vectors: np.ndarray,
    index,
    plan: IndexPlan,
    queries: np.ndarray,
    k: int,
    norms: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The k nearest places of each query: (Euclidean distances [Q, k] float32, indices [Q, k]
    int64, -1 where fewer were found). Exact for "flat"; otherwise `index`'s shortlist, exactly
    re-ranked from `vectors` (and their `row_norms`, where given)."""
    import faiss

    q = np.ascontiguousarray(queries, dtype=np.float32)
    if q.ndim != 2 or q.shape[1] != vectors.shape[1]:
        raise ValueError(f"queries have shape {q.shape}, the places have {vectors.shape[1]} dims")
    k = max(1, min(int(k), len(vectors)))
    if plan.kind == "flat":
        d2, idx = faiss.knn(q, vectors, k)
        return np.sqrt(np.maximum(d2, 0.0)).astype(np.float32), idx.astype(np.int64)
    set_search_params(index, plan)  # the plan given is the one searched, whatever built it
    # one query: FAISS would split its probes across threads, 4x slower than one thread here
    threads = 1 if len(q) == 1 else faiss.omp_get_max_threads()
    with _omp_threads(threads):
        _, cand = index.search(q, max(k, min(plan.shortlist, len(vectors))))
    return exact_rerank(vectors, q, cand, k, norms=norms)


@contextlib.contextmanager
def _omp_threads(n: int):
    import faiss

    before = faiss.omp_get_max_threads()
    faiss.omp_set_num_threads(n)
    try:
        yield
    finally:
        faiss.omp_set_num_threads(before)
