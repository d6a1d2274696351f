"""How many signature neighbours "Joint + re-rank" should re-rank, chosen on simulation.

Takes prepared database and query sessions and a joint run (a finished demo, or a benchmark's
output), and prints R2L recall@1 of Joint and of Joint + re-rank at each candidate count, beside
exhaustive Scan Context, with the seconds each re-ranking took. Run it on simulated data only:
settings are never chosen on the real scans.

    python benchmarks/rerank_candidates.py --database demo_out/splits/session_00_test.npz \\
        --query demo_out/splits/session_01_test.npz --checkpoint demo_out/runs/joint
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from radar2lidar.config import EvaluationConfig
from radar2lidar.evaluation.metrics import recall_at_n
from radar2lidar.evaluation.rerank import rerank
from radar2lidar.evaluation.retrieval import retrieve_descriptors, retrieve_scan_context
from radar2lidar.pipelines.descriptors import DescriptorBank, load_embedders, load_sessions


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--database", type=Path, required=True)
    ap.add_argument("--query", type=Path, required=True)
    ap.add_argument("--checkpoint", type=Path, required=True, help="joint training run")
    ap.add_argument("--counts", default="5,10,25,50,100,250", help="candidate counts")
    ap.add_argument("--distance", type=float, default=3.0)
    args = ap.parse_args()
    db, q = load_sessions(args.database, args.query)
    bank = DescriptorBank(
        {"database": db, "query": q},
        load_embedders({"joint": args.checkpoint}, db.radar_sc.shape[1:]),
    )
    counts = [min(int(c), len(db)) for c in args.counts.split(",")]
    cfg = EvaluationConfig(max_n=max(counts), distance_threshold=args.distance)

    def r1(ranking) -> float:
        return 100 * recall_at_n(ranking, q.poses, db.poses, args.distance, 1)["recall@1"]

    sc = retrieve_scan_context(q.radar_sc, db.lidar_sc, cfg, with_pr=False, exhaustive=True)
    first = retrieve_descriptors(
        bank.get("joint", "query", "radar"), bank.get("joint", "database", "lidar"), cfg,
        with_pr=False,
    )  # fmt: skip
    q_emb = bank.embeddings("joint_rerank", "query", "radar")
    db_emb = bank.embeddings("joint_rerank", "database", "lidar")
    print(f"{len(q)} queries, {len(db)} database frames, R2L recall@1 at {args.distance:g} m")
    print(f"Scan Context (exhaustive): {r1(sc.ranking):.1f}   Joint: {r1(first.ranking):.1f}")
    for k in counts:
        t0 = time.perf_counter()
        r = rerank(first, q_emb, db_emb, k)
        print(f"Joint + re-rank, {k:4d} candidates: {r1(r.ranking):5.1f} "
              f"({time.perf_counter() - t0:.2f} s)")  # fmt: skip


if __name__ == "__main__":
    main()
