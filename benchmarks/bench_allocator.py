"""glibc's default thresholds against those of `radar2lidar.allocator.keep_freed_memory` (what
the CLI sets): milliseconds and minor page faults per unit of work, each setting in its own
fresh process, alternating in the same run. glibc's own thresholds move: once a process frees a
block of up to 32 MB they rise to it, so `warmed` (a 30 MB block freed first) is what a process
that has already done such work gets without the fixed thresholds.

- `--case rerank`: one query's re-rank, Joint + re-rank's: the embeddings' shift search of
  `--candidates` places and the Scan Context term of the same pairs
  (`evaluation.rerank.rerank_distances`), one query at a time, on random 40 x 120 images (the
  cost does not depend on the values).
- `--case training`: one training step of the shipped recipe's network (width 16, 16 triplets;
  `bench_model.training_modes`).

    python benchmarks/bench_allocator.py --case rerank --places 20000 --candidates 100 --rounds 5
    python benchmarks/bench_allocator.py --case training --queries 5 --rounds 5
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import numpy as np

MODES = ("default", "warmed", "kept")  # fresh process; after freeing a 30 MB block; the CLI's

WARM_BYTES = 30 << 20  # under glibc's 32 MB ceiling: the highest its own thresholds go


def rerank_case(places: int, candidates: int, queries: int):
    """(one query's re-rank by index, the distances it gave)."""
    from radar2lidar.evaluation.rerank import ScanContextTerm, rerank_distances

    rng = np.random.default_rng(0)
    embeddings = rng.standard_normal((places, 40, 120), dtype=np.float32)
    polar = rng.random((places, 40, 120), dtype=np.float32)
    shortlists = rng.integers(0, places, (queries, 1, candidates))
    dist = []

    def one(i: int) -> None:
        term = ScanContextTerm(polar[i : i + 1], polar, weight=1.0)
        dist.append(rerank_distances(embeddings[i : i + 1], embeddings, shortlists[i], term)[0])

    return one, dist


def training_case():
    """(one training step by index, nothing to compare: the step is bench_model's)."""
    import torch
    from bench_model import training_modes

    _, step = training_modes(16, 16, torch.device("cpu"))[1]
    return lambda i: step(), []


def worker(args: argparse.Namespace) -> dict[str, float]:
    from radar2lidar.allocator import keep_freed_memory

    if args.worker == "kept" and not keep_freed_memory():
        raise SystemExit("keep_freed_memory() set nothing here (not glibc, or MALLOC_* set)")
    if args.worker == "warmed":  # glibc raises its moving thresholds when a block is freed
        np.ones(WARM_BYTES // 4, np.float32).fill(0)
    if args.case == "rerank":
        one, dist = rerank_case(args.places, args.candidates, args.queries)
    else:
        one, dist = training_case()
    one(0)  # warm-up: imports, FFT plans, torch's first allocations
    dist.clear()
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    t0 = time.perf_counter()
    for i in range(args.queries):
        one(i)
    ms = 1000 * (time.perf_counter() - t0) / args.queries
    faults = (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults) / args.queries
    return {"ms": ms, "faults": faults, "checksum": float(np.sum(dist))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", choices=("rerank", "training"), default="rerank")
    ap.add_argument("--places", type=int, default=20_000)
    ap.add_argument("--candidates", type=int, default=100)
    ap.add_argument("--queries", type=int, default=200, help="queries (or steps) a process")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--worker", choices=MODES, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(args)))
        return
    runs: dict[str, list[dict[str, float]]] = {mode: [] for mode in MODES}
    for _ in range(args.rounds):
        for mode in runs:
            cmd = [sys.executable, __file__, "--worker", mode, "--case", args.case,
                   "--places", str(args.places), "--candidates", str(args.candidates),
                   "--queries", str(args.queries)]  # fmt: skip
            out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
            runs[mode].append(json.loads(out.splitlines()[-1]))
    unit = "query" if args.case == "rerank" else "step"
    for mode, rows in runs.items():
        ms = [r["ms"] for r in rows]
        faults = np.median([r["faults"] for r in rows])
        each = " ".join(f"{x:.2f}" for x in ms)
        print(f"{mode} thresholds: median {np.median(ms):.2f} ms a {unit} ({each}), "
              f"{faults:.0f} minor faults a {unit}")  # fmt: skip
    for base in ("default", "warmed"):
        ratios = [k["ms"] / b["ms"] for k, b in zip(runs["kept"], runs[base], strict=True)]
        print(f"kept / {base}, per round: median {np.median(ratios):.2f} "
              f"({min(ratios):.2f}-{max(ratios):.2f})")  # fmt: skip
    if args.case == "rerank":
        same = len({r["checksum"] for rows in runs.values() for r in rows}) == 1
        print(f"the same distances in every process: {same}")


if __name__ == "__main__":
    main()
