"""Does a `cpu`-preset model become useful in minutes? Train on real-map renderings and measure.

Lidar scan contexts are rendered from a real bird's-eye lidar map (/work/shared/real/maps) at
the real poses of several drives; radar ones are a degraded copy (60 % of returns, clutter,
azimuth blur, noise). Training uses two drives over the first part of the route; the test is
radar queries of a third drive against a lidar database of the first, on the rest of the route
(places never seen in training). Reports recall@1 (within 3 m) for the trained joint model,
the same network untrained, and the wall time of training.

    /tmp/venv/bin/python benchmarks/model_quality.py /work/shared/real/maps/kaist --preset cpu
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree

from radar2lidar.config import RepresentationConfig, load_config
from radar2lidar.datasets.occupancy_map import load_occupancy_map, load_pose_file
from radar2lidar.inference.embedder import Embedder, load_embedder
from radar2lidar.model.network import PlaceNetwork
from radar2lidar.preprocessing.store import PreparedSequence, save_prepared
from radar2lidar.training.trainer import train


def render_polar(occ, poses: np.ndarray, rep: RepresentationConfig, sub: int = 3) -> np.ndarray:
    """uint8 [N, R, S]: 1 where any of sub x sub samples of a polar cell hits an occupied pixel."""
    r_edges = (np.arange(rep.rings * sub) + 0.5) / (rep.rings * sub) * rep.max_range
    a_edges = (np.arange(rep.sectors * sub) + 0.5) / (rep.sectors * sub) * 2 * np.pi
    rr, aa = np.meshgrid(r_edges, a_edges, indexing="ij")
    out = np.zeros((len(poses), rep.rings, rep.sectors), np.uint8)
    h, w = occ.occupied.shape
    for i, (x, y, yaw) in enumerate(poses):
        px = x + rr * np.cos(aa + yaw)
        py = y + rr * np.sin(aa + yaw)
        cr = occ.world_to_pixel(np.stack([px.ravel(), py.ravel()], 1))
        ok = (cr[:, 0] >= 0) & (cr[:, 0] < w) & (cr[:, 1] >= 0) & (cr[:, 1] < h)
        hit = np.zeros(len(cr), bool)
        hit[ok] = occ.occupied[cr[ok, 1], cr[ok, 0]]
        cells = hit.reshape(rep.rings, sub, rep.sectors, sub).any(axis=(1, 3))
        out[i] = cells
    return out


def fake_radar(lidar: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    keep = (lidar > 0) & (rng.random(lidar.shape) < 0.6)
    clutter = rng.random(lidar.shape) < 0.02
    hits = (keep | clutter).astype(np.float32)
    blurred = (hits + np.roll(hits, 1, 2) + np.roll(hits, -1, 2)) / 3
    radar = np.clip(0.8 * blurred + rng.normal(0.05, 0.05, lidar.shape), 0, 1)
    return (radar * 255).round().astype(np.uint8)


def make_sequence(name, occ, poses, rep, rng) -> PreparedSequence:
    lidar = render_polar(occ, poses, rep)
    return PreparedSequence(
        name=name,
        source="real-map rendering",
        timestamps=np.arange(len(poses), dtype=np.int64) * 250_000,
        poses=poses,
        radar_sc=fake_radar(lidar, rng),
        lidar_sc=lidar,
        config=rep,
    )


def recall_at_1(emb: Embedder, query: PreparedSequence, db: PreparedSequence) -> float:
    q = emb.signatures(query.radar_images(), "radar")
    d = emb.signatures(db.lidar_images(), "lidar")
    nearest = cKDTree(d).query(q, k=1)[1]
    has_match = cKDTree(db.poses[:, :2]).query(query.poses[:, :2], k=1)[0] < 3.0
    err = np.linalg.norm(db.poses[nearest, :2] - query.poses[:, :2], axis=1)
    return float((err[has_match] < 3.0).mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("map_dir", type=Path)
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--stride", type=int, default=3, help="keep every n-th radar frame")
    ap.add_argument("--train-fraction", type=float, default=0.3, help="of the route, for training")
    args = ap.parse_args()
    cfg = load_config(args.preset, overrides=args.overrides)
    rep = cfg.representation
    occ = load_occupancy_map(args.map_dir / "map.yaml")
    sessions = sorted(args.map_dir.glob("poses_*.txt"))[:3]
    if len(sessions) < 3:
        sys.exit(f"{args.map_dir}: need three poses_*.txt drives")
    drives = [load_pose_file(p)[:: args.stride] for p in sessions]
    drives = [d[np.abs(d[:, :2]).sum(1) > 0] for d in drives]  # drop all-zero initial rows
    first = drives[0]
    split = first[int(args.train_fraction * len(first)), :2]
    cut = int(args.train_fraction * len(first))
    train_tree = cKDTree(first[:cut, :2])
    rng = np.random.default_rng(0)
    in_train = [train_tree.query(d[:, :2], k=1)[0] < 20.0 for d in drives]
    with tempfile.TemporaryDirectory() as tmp:
        paths = []
        for i in (0, 1):
            seq = make_sequence(f"train{i}", occ, drives[i][in_train[i]], rep, rng)
            paths.append(Path(tmp) / f"train{i}.npz")
            save_prepared(paths[-1], seq)
        far = [train_tree.query(d[:, :2], k=1)[0] > 50.0 for d in drives]
        db = make_sequence("db", occ, drives[0][far[0]], rep, rng)
        query = make_sequence("query", occ, drives[2][far[2]], rep, rng)
        print(f"split near {split}; train frames {[int(m.sum()) for m in in_train[:2]]}, "
              f"test db {len(db)} / queries {len(query)}")  # fmt: skip
        torch.manual_seed(cfg.training.seed)
        untrained = Embedder(PlaceNetwork(cfg.model), "joint", torch.device("cpu"),
                             (rep.rings, rep.sectors))  # fmt: skip
        print(f"untrained network: radar-to-lidar recall@1 {recall_at_1(untrained, query, db):.3f}")
        t0 = time.perf_counter()
        run = train(cfg, paths, Path(tmp) / "run", progress=False)
        minutes = (time.perf_counter() - t0) / 60
        emb = load_embedder(run)
        r2l = recall_at_1(emb, query, db)
        print(f"trained ({cfg.model.base_channels} wide, {cfg.training.epochs} x "
              f"{cfg.training.triplets_per_epoch} triplets) in {minutes:.1f} min: "
              f"radar-to-lidar recall@1 {r2l:.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
