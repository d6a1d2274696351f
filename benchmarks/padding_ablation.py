"""How much circular sector padding matters for retrieval, against the published zero padding.

Takes a finished demo (`radar2lidar demo --out DIR`). It trains a second joint model on the
demo's training splits with `model.circular_padding=false`, into DIR/ablation/zero_padding
(resumable). Both models then answer the demo's queries twice: as recorded, and with every
query image rotated by a random yaw (a circular sector shift, as if the vehicle had faced
another way). Prints recall@1 at the evaluation distance for every task.

    python benchmarks/padding_ablation.py --demo demo_out
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from radar2lidar.config import load_config
from radar2lidar.evaluation.retrieval import retrieve_descriptors
from radar2lidar.evaluation.scoring import task_metrics
from radar2lidar.inference.embedder import Embedder, load_embedder
from radar2lidar.preprocessing.store import PreparedSequence, load_prepared
from radar2lidar.training.trainer import train
from radar2lidar.vocabulary import TASKS


def rotated(seq: PreparedSequence, seed: int) -> tuple[PreparedSequence, np.ndarray]:
    """A copy whose every frame is yawed by a random whole number of sectors."""
    n_sectors = seq.radar_sc.shape[-1]
    shifts = np.random.default_rng(seed).integers(0, n_sectors, len(seq))
    cols = (np.arange(n_sectors)[None, :] - shifts[:, None]) % n_sectors
    cols = np.broadcast_to(cols[:, None, :], seq.radar_sc.shape)
    return dataclasses.replace(
        seq,
        name=f"{seq.name}_rotated",
        radar_sc=np.take_along_axis(seq.radar_sc, cols, axis=2),
        lidar_sc=np.take_along_axis(seq.lidar_sc, cols, axis=2),
    ), shifts


def recalls(emb: Embedder, db: PreparedSequence, query: PreparedSequence, cfg) -> dict:
    """Recall@1 per task, retrieved and scored as `radar2lidar evaluate` does."""
    out = {}
    for task, (q_mod, db_mod) in TASKS.items():
        q_sig = emb.signatures(query.images(q_mod), q_mod)
        r = retrieve_descriptors(q_sig, emb.signatures(db.images(db_mod), db_mod), cfg,
                                 with_pr=False)  # fmt: skip
        out[task] = task_metrics(r, query.poses, db.poses, cfg)["recall@1"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--demo", type=Path, required=True, help="a finished demo's --out folder")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random query yaws")
    args = ap.parse_args()
    cfg = load_config("cpu", args.demo / "config.yaml", environ={})
    splits = args.demo / "splits"
    train_paths = sorted(splits.glob("*_train.npz"))
    db, query = (load_prepared(splits / f"session_0{i}_test.npz") for i in (0, 1))
    zero_cfg = cfg.model_copy(deep=True)
    zero_cfg.model.circular_padding = False
    t0 = time.perf_counter()
    zero_run = args.demo / "ablation" / "zero_padding"
    train(zero_cfg, train_paths, zero_run, resume=True, progress=True)
    print(f"zero-padding model trained (or resumed) in {time.perf_counter() - t0:.0f} s")
    models = {"circular (ours)": load_embedder(args.demo / "runs" / "joint"),
              "zeros (published)": load_embedder(zero_run)}  # fmt: skip
    turned, shifts = rotated(query, args.seed)
    distance = cfg.evaluation.distance_threshold
    print(f"\n{len(db)} database and {len(query)} query frames; rotated queries yawed by "
          f"{shifts.min()}-{shifts.max()} sectors (3 degrees each); recall@1 (%) at "
          f"{distance:g} m\n")  # fmt: skip
    print("| padding | queries | " + " | ".join(TASKS) + " |")
    print("|---|---|" + "---|" * len(TASKS))
    for name, emb in models.items():
        for label, q in (("as driven", query), ("random yaw", turned)):
            r = recalls(emb, db, q, cfg.evaluation)
            print(f"| {name} | {label} | " + " | ".join(f"{100 * r[t]:.1f}" for t in TASKS) + " |")


if __name__ == "__main__":
    main()
