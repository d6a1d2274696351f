"""Nearest-neighbour retrieval of database descriptors for each query (Euclidean distance).

FAISS is the default because it is exact, fast and scales to approximate indexes (IVF, HNSW) on
large maps; the scipy KD-tree and the numpy brute-force paths exist so results can be checked
against an independent implementation and used where FAISS is unavailable.
"""

from __future__ import annotations

import math
import weakref
from typing import Literal

import numpy as np

from radar2lidar.fingerprint import array_digest

Backend = Literal["faiss", "kdtree", "numpy"]
IndexKind = Literal["auto", "flat", "ivf", "hnsw"]


def _as_f32(x: np.ndarray, name: str) -> np.ndarray:
    x = np.ascontiguousarray(np.asarray(x, dtype=np.float32))
    if x.ndim != 2:
        raise ValueError(f"{name} must be 2-D [N, D], got shape {x.shape}")
    return x


def build_faiss_index(
    database: np.ndarray,
    kind: IndexKind = "flat",
    *,
    nlist: int | None = None,
    nprobe: int = 8,
    hnsw_m: int = 32,
    ef_search: int = 64,
    seed: int = 0,
):
    """A FAISS L2 index over `database`: exact flat, or IVF / HNSW for large maps."""
    import faiss

    db = _as_f32(database, "database")
    n, dim = db.shape
    if kind == "flat":
        index = faiss.IndexFlatL2(dim)
    elif kind == "ivf":
        cells = nlist or max(1, int(round(math.sqrt(n))))
        cells = max(1, min(cells, n))
        quantizer = faiss.IndexFlatL2(dim)
        index = faiss.IndexIVFFlat(quantizer, dim, cells, faiss.METRIC_L2)
        index.cp.seed = seed
        index.cp.min_points_per_centroid = 1  # small maps: do not warn, just train
        index.train(db)
        index.nprobe = min(nprobe, cells)
    elif kind == "hnsw":
        index = faiss.IndexHNSWFlat(dim, hnsw_m)
        index.hnsw.efSearch = ef_search
    else:
        raise ValueError(f"unknown index kind {kind!r}")
    index.add(db)
    return index


def _knn_numpy(db: np.ndarray, q: np.ndarray, k: int, chunk: int = 1024):
    db_sq = np.einsum("ij,ij->i", db, db, dtype=np.float64)
    dist = np.empty((len(q), k), np.float32)
    idx = np.empty((len(q), k), np.int64)
    for s in range(0, len(q), chunk):
        qc = q[s : s + chunk].astype(np.float64)
        d2 = np.einsum("ij,ij->i", qc, qc)[:, None] + db_sq[None, :] - 2.0 * qc @ db.T
        np.maximum(d2, 0.0, out=d2)
        part = np.argpartition(d2, k - 1, axis=1)[:, :k] if k < db.shape[0] else None
        if part is None:
            part = np.broadcast_to(np.arange(db.shape[0]), d2.shape)
        pd = np.take_along_axis(d2, part, axis=1)
        order = np.lexsort((part, pd), axis=1)  # ties broken by index, like FAISS
        idx[s : s + chunk] = np.take_along_axis(part, order, axis=1)
        dist[s : s + chunk] = np.sqrt(np.take_along_axis(pd, order, axis=1))
    return dist, idx


def knn(
    database: np.ndarray,
    queries: np.ndarray,
    k: int,
    *,
    backend: Backend = "faiss",
    index: IndexKind = "auto",
    auto_probes: int | None = None,
    **index_options,
) -> tuple[np.ndarray, np.ndarray]:
    """The k nearest database rows of each query: (distances [Q, k] float32, indices [Q, k]).

    Distances are Euclidean (not squared), sorted ascending. `k` is clipped to the database size.
    `index` applies to the FAISS backend only; the others are always exact. "auto" chooses by
    database size (`ann.plan_index`): exact flat search up to `ann.FLAT_MAX_PLACES` places, then
    IVF-PQ with an exactly re-ranked shortlist, probing `auto_probes` cells (None: its plan's).
    """
    db = _as_f32(database, "database")
    q = _as_f32(queries, "queries")
    if db.shape[1] != q.shape[1]:
        raise ValueError(f"database has {db.shape[1]} dims but queries have {q.shape[1]}")
    if len(db) == 0:
        raise ValueError("the database is empty")
    k = max(1, min(int(k), len(db)))
    if backend == "faiss" and index == "auto":
        from radar2lidar.evaluation.ann import ann_search, plan_index

        plan = plan_index(len(db), db.shape[1], nprobe=auto_probes)
        if plan.kind != "flat":
            index_of_db, norms = auto_index(db, plan)
            return ann_search(db, index_of_db, plan, q, k, norms)
        index = "flat"
    if backend == "faiss":
        faiss_index = build_faiss_index(db, index, **index_options)
        d2, idx = faiss_index.search(q, k)
        return np.sqrt(np.maximum(d2, 0.0)).astype(np.float32), idx.astype(np.int64)
    if backend == "kdtree":
        from scipy.spatial import cKDTree

        dist, idx = cKDTree(db).query(q, k=k)
        dist, idx = dist.reshape(len(q), k), idx.reshape(len(q), k)
        return dist.astype(np.float32), idx.astype(np.int64)
    if backend == "numpy":
        return _knn_numpy(db, q, k)
    raise ValueError(f"unknown backend {backend!r}")


_last_auto_index: list = []  # [(key, weakref to the array's memory, index, norms)]: one entry


def auto_index(db: np.ndarray, plan) -> tuple:
    """The index of `knn`'s automatic path over `db` and the rows' `ann.row_norms` (which
    change no bit of a search, only spare it work), kept for the next call on the same array.

    `evaluate` searches one database once per task and method, and IVF-PQ takes seconds to build
    at 100,000 places. The key is the array's memory (its owner while that lives, address,
    shape and strides), what of the plan builds the index (any probes search it), and a digest
    of 64 of its rows against arrays rewritten in place. Hashing all of it would cost more than
    a search.
    """
    from radar2lidar.evaluation.ann import build_index, row_norms

    owner = db
    while isinstance(owner.base, np.ndarray):
        owner = owner.base
    address = db.__array_interface__["data"][0]
    sample = db[:: max(1, len(db) // 64)]
    key = (id(owner), address, db.shape, db.strides, plan.built_by(), array_digest(sample))
    if _last_auto_index and _last_auto_index[0][0] == key and _last_auto_index[0][1]() is owner:
        return _last_auto_index[0][2:]
    index, norms = build_index(db, plan), row_norms(db)
    _last_auto_index[:] = [(key, weakref.ref(owner), index, norms)]
    return index, norms


def warm_index(database: np.ndarray, cfg) -> None:
    """Build the index `knn_from_config` would search `database` with, before any timing: a
    map's index is built offline, not per query."""
    if cfg.backend == "faiss" and cfg.index == "auto":
        from radar2lidar.evaluation.ann import plan_index

        db = _as_f32(database, "database")
        plan = plan_index(len(db), db.shape[1])  # probes are the search's: any serve the index
        if plan.kind != "flat":
            auto_index(db, plan)


def knn_from_config(database: np.ndarray, queries: np.ndarray, k: int, cfg) -> tuple:
    """`knn` with the backend and index options of an `EvaluationConfig`."""
    opts = {}
    if cfg.backend == "faiss":
        opts = {
            "nlist": cfg.ivf_nlist,
            "nprobe": cfg.ivf_nprobe,
            "hnsw_m": cfg.hnsw_m,
            "ef_search": cfg.hnsw_ef_search,
        }
    return knn(
        database,
        queries,
        k,
        backend=cfg.backend,
        index=cfg.index,
        auto_probes=cfg.index_probes,
        **opts,
    )


def pairwise_distances(database: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Full Euclidean distance matrix [Q, M] float32, for PR curves where it fits in memory."""
    db = _as_f32(database, "database").astype(np.float64)
    q = _as_f32(queries, "queries").astype(np.float64)
    d2 = (q * q).sum(1)[:, None] + (db * db).sum(1)[None, :] - 2.0 * q @ db.T
    return np.sqrt(np.maximum(d2, 0.0)).astype(np.float32)
