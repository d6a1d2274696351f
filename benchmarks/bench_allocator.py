"""One query's re-rank of its shortlist with glibc's default thresholds against those of
`radar2lidar.allocator.keep_freed_memory` (what the CLI sets): milliseconds and minor page
faults a query, each setting in its own fresh process, the two alternating in the same run.

The re-rank is Joint + re-rank's: the embeddings' shift search of `--candidates` places and the
Scan Context term of the same pairs (`evaluation.rerank.rerank_distances`), one query at a time,
on random 40 x 120 images (the cost does not depend on the values).

    python benchmarks/bench_allocator.py --places 20000 --candidates 100 --rounds 5
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import numpy as np


def worker(mode: str, places: int, candidates: int, queries: int) -> dict[str, float]:
    from radar2lidar.allocator import keep_freed_memory
    from radar2lidar.evaluation.rerank import ScanContextTerm, rerank_distances

    if mode == "kept" and not keep_freed_memory():
        raise SystemExit("keep_freed_memory() set nothing here (not glibc, or MALLOC_* set)")
    rng = np.random.default_rng(0)
    embeddings = rng.standard_normal((places, 40, 120), dtype=np.float32)
    polar = rng.random((places, 40, 120), dtype=np.float32)
    shortlists = rng.integers(0, places, (queries, 1, candidates))
    dist = []

    def one(i: int) -> None:
        term = ScanContextTerm(polar[i : i + 1], polar, weight=1.0)
        dist.append(rerank_distances(embeddings[i : i + 1], embeddings, shortlists[i], term)[0])

    one(0)  # warm-up: imports, FFT plans
    dist.clear()
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    t0 = time.perf_counter()
    for i in range(queries):
        one(i)
    ms = 1000 * (time.perf_counter() - t0) / queries
    faults = (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults) / queries
    return {"ms": ms, "faults": faults, "checksum": float(np.sum(dist))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--places", type=int, default=20_000)
    ap.add_argument("--candidates", type=int, default=100)
    ap.add_argument("--queries", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--worker", choices=("default", "kept"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(args.worker, args.places, args.candidates, args.queries)))
        return
    runs: dict[str, list[dict[str, float]]] = {"default": [], "kept": []}
    for _ in range(args.rounds):
        for mode in runs:
            sizes = ["--places", str(args.places), "--candidates", str(args.candidates)]
            cmd = [
                sys.executable,
                __file__,
                "--worker",
                mode,
                *sizes,
                "--queries",
                str(args.queries),
            ]
            out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
            runs[mode].append(json.loads(out.splitlines()[-1]))
    for mode, rows in runs.items():
        ms = [r["ms"] for r in rows]
        faults = np.median([r["faults"] for r in rows])
        each = " ".join(f"{x:.2f}" for x in ms)
        print(f"{mode} thresholds: median {np.median(ms):.2f} ms a query ({each}), "
              f"{faults:.0f} minor faults a query")  # fmt: skip
    ratios = [k["ms"] / d["ms"] for k, d in zip(runs["kept"], runs["default"], strict=True)]
    same = len({r["checksum"] for rows in runs.values() for r in rows}) == 1
    print(f"kept / default, per round: median {np.median(ratios):.2f} "
          f"({min(ratios):.2f}-{max(ratios):.2f}); the same distances: {same}")  # fmt: skip


if __name__ == "__main__":
    main()
