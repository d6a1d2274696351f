"""Joint + re-rank's re-rank of a shortlist, one query at a time, with the candidates' spectra
made per query against a map's made once (`embedding_spectra`, `column_spectra`): milliseconds
a query, the two alternating in the same run, and a check that both give the same rankings,
distances and yaws to the bit.

    python benchmarks/bench_map_spectra.py --places 100000 --candidates 100
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from radar2lidar.allocator import keep_freed_memory
from radar2lidar.baselines.scan_context import column_spectra
from radar2lidar.evaluation.rerank import ScanContextTerm, embedding_spectra, rerank
from radar2lidar.evaluation.retrieval import Retrieval

WEIGHT = 0.25  # evaluation.rerank_scan_context_weight's default


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--places", type=int, default=100_000)
    ap.add_argument("--candidates", type=int, default=100, help="re-ranked places a query")
    ap.add_argument("--queries", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=6)
    args = ap.parse_args()
    keep_freed_memory()  # as the CLI does
    rng = np.random.default_rng(0)
    db_emb = rng.random((args.places, 40, 120), dtype=np.float32)
    db_sc = (rng.random((args.places, 40, 120)) * 255).astype(np.uint8)
    q_emb = rng.random((args.queries, 40, 120), dtype=np.float32)
    q_sc = (rng.random((args.queries, 40, 120)) * 255).astype(np.uint8)
    cand = rng.integers(0, args.places, (args.queries, args.candidates))
    t0 = time.perf_counter()
    tables = embedding_spectra(db_emb), column_spectra(db_sc)
    build_s = time.perf_counter() - t0

    def one(i: int, made: tuple | None) -> Retrieval:
        first = Retrieval(cand[i : i + 1], np.zeros((1, args.candidates), np.float32))
        spectra, sc_spectra = made or (None, None)
        term = ScanContextTerm(q_sc[i : i + 1], db_sc, WEIGHT, sc_spectra)
        return rerank(first, q_emb[i : i + 1], db_emb, args.candidates, term, spectra)

    same = all(
        np.array_equal(getattr(one(i, None), f), getattr(one(i, tables), f))
        for i in range(args.queries)
        for f in ("ranking", "distances", "yaw")
    )
    ms: dict[str, list[float]] = {"per query": [], "made once": []}
    for _ in range(args.rounds):
        for label, made in (("per query", None), ("made once", tables)):
            t0 = time.perf_counter()
            for i in range(args.queries):
                one(i, made)
            ms[label].append(1000 * (time.perf_counter() - t0) / args.queries)
    ratios = [o / p for o, p in zip(ms["made once"], ms["per query"], strict=True)]
    for label, t in ms.items():
        print(f"spectra {label}: median {np.median(t):.2f} ms a query (" +
              " ".join(f"{x:.2f}" for x in t) + ")")  # fmt: skip
    print(f"made once / per query, per round: median {np.median(ratios):.2f} "
          f"({min(ratios):.2f}-{max(ratios):.2f}); the same to the bit: {same}; "
          f"the map's spectra made in {build_s:.1f} s")  # fmt: skip


if __name__ == "__main__":
    main()
