"""Which training recipe pays: mining, radar augmentation, steps and width, on simulation.

Trains the joint model with each recipe on a finished demo's training split and prints recall@1
of Joint and Joint + re-rank on its test split (L2L, R2R, R2L at the demo's 3 m), beside
exhaustive Scan Context, with each recipe's training time. Runs are resumable: a finished recipe
is evaluated again, not retrained. Simulation only: recipes are never chosen on real scans.

    radar2lidar demo --out demo_out
    python benchmarks/training_recipes.py demo_out               # every recipe
    python benchmarks/training_recipes.py demo_out --only paper,batch-hard+augment
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from radar2lidar.config import EvaluationConfig, load_config
from radar2lidar.evaluation.metrics import recall_at_n
from radar2lidar.evaluation.rerank import rerank
from radar2lidar.evaluation.retrieval import retrieve_descriptors, retrieve_scan_context
from radar2lidar.pipelines.descriptors import DescriptorBank, load_embedders, load_sessions
from radar2lidar.training.trainer import train

PAPER = ["training.mining=paper"]
HARD = ["training.mining=batch-hard"]
AUGMENT = ["training.radar_augment.enabled=true"]
BF16 = ["training.precision=bfloat16"]
STEPS_450 = ["training.triplets_per_epoch=2400"]  # 3 epochs x 150 steps of 16
RECIPES: dict[str, list[str]] = {
    "paper": PAPER,  # the cpu preset's recipe before this benchmark
    "batch-hard": HARD,  # the cpu preset's recipe now
    "batch-hard+augment": HARD + AUGMENT,
    "batch-hard+bfloat16": HARD + BF16,
    "batch-hard+450": HARD + STEPS_450,
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("demo", type=Path, help="a finished demo's output directory")
    ap.add_argument("--only", default=None, help="comma-separated recipe names")
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--threads", type=int, default=None, help="training threads (default: all)")
    args = ap.parse_args()
    names = args.only.split(",") if args.only else list(RECIPES)
    splits = args.demo / "splits"
    train_paths = sorted(splits.glob("*_train.npz"))
    db, q = load_sessions(splits / "session_00_test.npz", splits / "session_01_test.npz")
    ecfg = load_config(args.preset, environ={}).evaluation
    cfg_eval = EvaluationConfig(**{**ecfg.model_dump(), "max_n": ecfg.rerank_length()})
    d = cfg_eval.distance_threshold

    def r1(ranking, query_poses, db_poses) -> float:
        return 100 * recall_at_n(ranking, query_poses, db_poses, d, 1)["recall@1"]

    sc = retrieve_scan_context(q.radar_sc, db.lidar_sc, cfg_eval, with_pr=False, exhaustive=True)
    print(f"{len(q)} queries, {len(db)} database frames, recall@1 at {d:g} m; "
          f"Scan Context (exhaustive) R2L {r1(sc.ranking, q.poses, db.poses):.1f}\n")  # fmt: skip
    print("| recipe | train s | L2L | R2R | R2L | R2L + re-rank |")
    print("|---|---:|---:|---:|---:|---:|")
    for name in names:
        overrides = [*RECIPES[name]] + (
            [f"training.num_threads={args.threads}"] * bool(args.threads)
        )
        cfg = load_config(args.preset, overrides=overrides, environ={})
        run = args.demo / "recipes" / name
        t0 = time.perf_counter()
        train(cfg, train_paths, run, resume=True, progress=False)
        seconds = time.perf_counter() - t0
        bank = DescriptorBank({"database": db, "query": q}, load_embedders({"joint": run}, None))
        row = []
        for qm, dm in (("lidar", "lidar"), ("radar", "radar"), ("radar", "lidar")):
            first = retrieve_descriptors(
                bank.get("joint", "query", qm), bank.get("joint", "database", dm), cfg_eval,
                with_pr=False,
            )  # fmt: skip
            row.append(r1(first.ranking, q.poses, db.poses))
        q_emb = bank.embeddings("joint_rerank", "query", "radar")
        db_emb = bank.embeddings("joint_rerank", "database", "lidar")
        reranked = rerank(first, q_emb, db_emb, cfg_eval.rerank_length())
        row.append(r1(reranked.ranking, q.poses, db.poses))
        print(
            f"| {name} | {seconds:.0f} | " + " | ".join(f"{v:.1f}" for v in row) + " |", flush=True
        )


if __name__ == "__main__":
    main()
