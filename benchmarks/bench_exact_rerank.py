"""The exact re-rank of an IVF-PQ shortlist with and without the rows' cached squared norms
(`evaluation.ann.row_norms`): milliseconds a query, one query at a time, the two alternating in
the same run, and a check that both give the same distances to the bit.

    python benchmarks/bench_exact_rerank.py --places 100000 --dim 1024 --shortlist 1000
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from radar2lidar.evaluation.ann import exact_rerank, row_norms


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--places", type=int, default=100_000)
    ap.add_argument("--dim", type=int, default=1024)
    ap.add_argument("--shortlist", type=int, default=1000, help="candidates a query")
    ap.add_argument("--queries", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=6)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    vectors = rng.random((args.places, args.dim), dtype=np.float32)
    queries = rng.random((args.queries, args.dim), dtype=np.float32)
    cand = rng.integers(0, args.places, (args.queries, 1, args.shortlist))
    norms = row_norms(vectors)
    same = all(
        np.array_equal(
            exact_rerank(vectors, queries[i : i + 1], cand[i], args.shortlist)[0],
            exact_rerank(vectors, queries[i : i + 1], cand[i], args.shortlist, norms=norms)[0],
        )  # fmt: skip
        for i in range(args.queries)
    )
    ms: dict[str, list[float]] = {"without": [], "with": []}
    for _ in range(args.rounds):
        for label, table in (("without", None), ("with", norms)):
            t0 = time.perf_counter()
            for i in range(args.queries):
                exact_rerank(vectors, queries[i : i + 1], cand[i], args.shortlist, norms=table)
            ms[label].append(1000 * (time.perf_counter() - t0) / args.queries)
    ratios = [w / o for w, o in zip(ms["with"], ms["without"], strict=True)]
    for label, t in ms.items():
        print(f"{label} the norms: median {np.median(t):.2f} ms a query (" +
              " ".join(f"{x:.2f}" for x in t) + ")")  # fmt: skip
    spread = f"{min(ratios):.2f}-{max(ratios):.2f}"
    print(f"with / without, per round: median {np.median(ratios):.2f} ({spread}); "
          f"the same distances to the bit: {same}")  # fmt: skip


if __name__ == "__main__":
    main()
