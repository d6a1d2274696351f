"""`benchmark retrieval`: the size-chosen index on a synthetic bank of N places against exact
search: build time, memory, ms per query (batched and one at a time), recall@1 loss."""

from __future__ import annotations

import dataclasses
import resource
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from radar2lidar.inference.signature_index import open_bank_index
from radar2lidar.io_utils import locks_output, savez_atomic, write_json_atomic
from radar2lidar.simulation.signature_bank import SyntheticBank, write_synthetic_bank

RESULT_FILE = "retrieval_benchmark.json"


def _memory_mb() -> dict[str, float]:
    """Peak resident set so far, and now its anonymous (copied) and file-backed (mapped) parts."""
    out = {"peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            name, _, value = line.partition(":")
            if name in ("RssAnon", "RssFile"):
                out[f"{name[3:].lower()}_rss_mb"] = int(value.split()[0]) / 1024
    except OSError:  # not Linux
        pass
    return out


def synthetic_bank(
    out: Path, spec: SyntheticBank, queries: int, log
) -> tuple[Path, np.ndarray, np.ndarray]:
    """The synthetic bank and its queries under OUT, drawn once per setting."""
    stem = f"bank_{spec.places}x{spec.dim}_seed{spec.seed}_q{spec.query_noise:g}"
    bank, qfile = out / f"{stem}.npy", out / f"{stem}.queries.npz"
    if bank.is_file() and qfile.is_file():
        with np.load(qfile, allow_pickle=False) as z:
            if len(z["places"]) == min(queries, spec.places):
                return bank, z["signatures"], z["places"]
    log(f"drawing {spec.places:,} synthetic signatures of {spec.dim} values into {bank}")
    sigs, places = write_synthetic_bank(bank, spec, queries)
    savez_atomic(qfile, signatures=sigs, places=places)
    return bank, sigs, places


def recall_at_1(spec: SyntheticBank, query_places: np.ndarray, top1: np.ndarray, tol_m: float):
    """Share of queries whose first match is on the query's drive within `tol_m` of it."""
    qd, qs = spec.drive_and_step(query_places)
    md, ms = spec.drive_and_step(np.maximum(top1, 0))
    return float(np.mean((top1 >= 0) & (qd == md) & (np.abs(qs - ms) * spec.spacing_m <= tol_m)))


def _ms_per_query(search: Callable[[np.ndarray], object], queries: np.ndarray, batched: bool):
    """(wall, CPU of all threads) ms per query; on a shared machine the CPU time is the cost."""
    start, cpu = time.perf_counter(), time.process_time()
    if batched:
        search(queries)
    else:
        for row in queries:
            search(row[None])
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    return 1000 * wall / len(queries), 1000 * cpu / len(queries)


@locks_output
def run_retrieval_benchmark(
    out: Path,
    spec: SyntheticBank,
    *,
    queries: int = 1000,
    single_queries: int = 200,
    threads: int = 2,
    tolerance_m: float = 3.0,
    log: Callable[[str], None] = print,
    **index_overrides,
) -> dict:
    """Draw (once) a synthetic bank of `spec.places`, open its index (built once, saved
    beside it), and compare its answers and speed with exact search on `threads` threads."""
    import faiss

    faiss.omp_set_num_threads(threads)
    bank, qsigs, qplaces = synthetic_bank(Path(out), spec, queries, log)
    start = time.perf_counter()
    index = open_bank_index(bank, log=log, **index_overrides)
    open_s = time.perf_counter() - start
    log(f"{'built' if index.built else 'read'} {index.plan.kind} index in {open_s:.1f} s")
    exact_s = time.perf_counter()
    _, exact = faiss.knn(qsigs, index.vectors, 1)  # the same mapping: RSS counts it once
    exact_ms = 1000 * (time.perf_counter() - exact_s) / len(qsigs)
    _, approx = index.search(qsigs, 1)
    single = qsigs[:single_queries]
    batched_ms, batched_cpu_ms = _ms_per_query(lambda q: index.search(q, 1), qsigs, True)
    single_ms, single_cpu_ms = _ms_per_query(lambda q: index.search(q, 1), single, False)
    recall_exact = recall_at_1(spec, qplaces, exact[:, 0], tolerance_m)
    recall_index = recall_at_1(spec, qplaces, approx[:, 0], tolerance_m)
    result = {
        "places": spec.places,
        "dim": spec.dim,
        "queries": len(qsigs),
        "threads": threads,
        "synthetic": dataclasses.asdict(spec),
        "plan": dataclasses.asdict(index.plan),
        "factory": index.plan.factory(spec.dim) if index.index is not None else "exact",
        "index_built": index.built,
        "index_open_s": open_s,
        "index_file_mb": index.path.stat().st_size / 2**20 if index.path else 0.0,
        "bank_file_mb": bank.stat().st_size / 2**20,
        "ms_per_query_batched": batched_ms,
        "ms_per_query_single": single_ms,
        "cpu_ms_per_query_batched": batched_cpu_ms,
        "cpu_ms_per_query_single": single_cpu_ms,
        "single_queries": len(single),
        "exact_ms_per_query_batched": exact_ms,
        "recall_at_1_exact": recall_exact,
        "recall_at_1_index": recall_index,
        "recall_at_1_loss_points": 100 * (recall_exact - recall_index),
        "top1_agreement_with_exact": float(np.mean(approx[:, 0] == exact[:, 0])),
        "tolerance_m": tolerance_m,
        **_memory_mb(),
    }
    write_json_atomic(Path(out) / RESULT_FILE, result)
    return result
