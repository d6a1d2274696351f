"""Recall@1 and ms per query against nprobe, on the bank and index `benchmark retrieval` left.

Why one IVF cell in 8: run `radar2lidar benchmark retrieval --places N --out OUT` first, then

    python benchmarks/bench_retrieval.py --out OUT --places N

It re-reads the saved index (nothing is rebuilt), searches the same queries exactly once, then
with each nprobe (batched, on --threads threads), and prints one row per setting.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import faiss
import numpy as np

from radar2lidar.inference.signature_index import open_bank_index
from radar2lidar.pipelines.retrieval_benchmark import recall_at_1, synthetic_bank
from radar2lidar.simulation.signature_bank import SyntheticBank


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--places", type=int, required=True)
    ap.add_argument("--queries", type=int, default=1000)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--fractions", type=int, nargs="+", default=[32, 16, 8, 4])
    args = ap.parse_args()
    faiss.omp_set_num_threads(args.threads)
    spec = SyntheticBank(args.places)
    bank, queries, places = synthetic_bank(args.out, spec, args.queries, print)
    index = open_bank_index(bank, log=print)
    _, exact = faiss.knn(queries, index.vectors, 1)
    base = recall_at_1(spec, places, exact[:, 0], 3.0)
    print(f"{index.plan.factory(spec.dim)}; exact recall@1 {100 * base:.1f} %")
    print("nprobe | ms/query batched | recall@1 % | loss, points | top-1 as exact %")
    for frac in args.fractions:
        index.plan = dataclasses.replace(index.plan, nprobe=max(1, index.plan.nlist // frac))
        start = time.perf_counter()
        top1 = index.search(queries, 1)[1][:, 0]
        ms = 1000 * (time.perf_counter() - start) / len(queries)
        rec = recall_at_1(spec, places, top1, 3.0)
        same = 100 * np.mean(top1 == exact[:, 0])
        loss = 100 * (base - rec)
        print(f"{index.plan.nprobe} | {ms:.2f} | {100 * rec:.1f} | {loss:.1f} | {same:.1f}")


if __name__ == "__main__":
    main()
