"""`localize` speed with a cached 750-place database: scans per second per stage, single scan
without and with metric refinement, against exhaustive Scan Context in the same run.

A simulated town (the `cpu` preset) gives the database (session 0's first 750 frames,
prepared) and the queries (session 1); both are made once under --work and reused. The
database's features and map are cached by a first, untimed pass, as `localize` caches them
under OUT, so what is timed is what each later query costs.

    python benchmarks/bench_localize.py [--work bench_localize --queries 300 --json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch

from radar2lidar.config import load_config
from radar2lidar.datasets.factory import open_sequence
from radar2lidar.evaluation.localization import pose_errors
from radar2lidar.inference.embedder import load_embedder
from radar2lidar.inference.pretrained import joint_run
from radar2lidar.pipelines import localize as loc
from radar2lidar.pipelines import localize_database as dbs
from radar2lidar.preprocessing.prepare import prepare_sequence
from radar2lidar.preprocessing.store import load_prepared, save_prepared
from radar2lidar.simulation.api import simulate

PLACES = 750


def database(work: Path) -> tuple[Path, Path]:
    """(prepared 750-place database, query session folder), simulated once."""
    cfg = load_config("cpu", None, ["simulation.route_length=1850"])
    sessions = simulate(cfg.simulation, work / "sim", progress=False)  # reuses finished ones
    full = prepare_sequence(sessions[0], work / "prep", cfg.representation, progress=False)
    seq = load_prepared(full)
    if len(seq) < PLACES:
        raise SystemExit(f"{full}: {len(seq)} frames, fewer than {PLACES}")
    path = work / f"database_{PLACES}.npz"
    cut = seq.select(np.arange(PLACES), seq.name)
    cut.source = seq.source
    save_prepared(path, cut)
    return path, sessions[1]


def timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("bench_localize"))
    ap.add_argument("--queries", type=int, default=300, help="query scans timed")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    db_path, query_dir = database(args.work)
    cfg = load_config("cpu")
    out = args.work / "loc"
    out.mkdir(exist_ok=True)
    db = dbs.from_prepared(db_path, None, out, cfg.representation, print, False)
    seq = open_sequence(query_dir)
    keep = np.arange(min(args.queries, len(seq)))
    seq_cut = _Subset(seq, keep)
    embedder = load_embedder(joint_run(None, log=lambda s: None))
    opts = {m: loc.LocalizeOptions(method=m) for m in loc.LOCALIZE_METHODS}
    opts["joint-signature"] = loc.LocalizeOptions(method="joint", shortlist="signature")
    truth = (None, db.prepared.poses)

    def place_distances(q, method):
        """(distance to every place, the shift function) of the queries, by `method`."""
        search = loc.PlaceSearch(db, opts[method], embedder, out, cfg.evaluation)
        dist, features = search.distances(q.images)
        return dist, lambda chosen: search.shifts(features, chosen)

    def refine_poses(q, poses):
        windows: dict = {}
        return np.array(
            [
                loc.refine_pose(db, windows, p, x)[0]
                for p, x in zip(q.detections, poses, strict=True)
            ]
        )

    # untimed: caches the database's features, as a first run does
    place_distances(
        loc.read_queries(_Subset(seq, keep[:2]), db, truth, opts["joint"], False, False), "joint"
    )

    q, t_read = timed(lambda: loc.read_queries(seq_cut, db, truth, opts["joint"], False, False))
    rows, n = {}, len(keep)
    for method in [*opts, *opts]:  # twice, the second round kept: the first warms torch up
        (dist, shift_to), t_match = timed(lambda m=method: place_distances(q, m))
        chosen = np.argmin(dist, axis=1)
        poses, t_yaw = timed(lambda c=chosen, f=shift_to: loc.poses_at(db, c, f(c)))
        rows[method] = {"match_s": t_match, "yaw_s": t_yaw, "poses": poses, "chosen": chosen}
    pts, t_detect = timed(
        lambda: loc.read_detections(seq_cut, opts["joint"], cfg.representation.max_range, False)
    )
    q.detections = pts
    j = rows["joint"]
    refined, t_refine = timed(lambda: refine_poses(q, j["poses"]))
    place_s = t_read + j["match_s"] + j["yaw_s"]
    sc_s = t_read + rows["scan-context"]["match_s"] + rows["scan-context"]["yaw_s"]
    err_place = pose_errors(j["poses"], q.truth)[0]
    err_ref = pose_errors(refined, q.truth)[0]
    ok = err_place <= 3.0
    result = {
        "machine": {"cpus": os.cpu_count(), "torch_threads": torch.get_num_threads()},
        "database_places": len(db.prepared),
        "queries": n,
        "seconds": {
            "read_and_scan_context": t_read,
            "joint_match": j["match_s"],
            "joint_yaw": j["yaw_s"],
            "joint_signature_shortlist_match": rows["joint-signature"]["match_s"],
            "scan_context_match": rows["scan-context"]["match_s"],
            "detections": t_detect,
            "refinement": t_refine,
        },
        "scans_per_s": {
            "single_scan_joint": n / place_s,
            "single_scan_scan_context": n / sc_s,
            "with_refinement_joint": n / (place_s + t_detect + t_refine),
        },
        "joint_vs_scan_context_match_speed": rows["scan-context"]["match_s"] / j["match_s"],
        "recall_3m_place": float(ok.mean()),
        "median_error_m_correct": {
            "place": float(np.median(err_place[ok])),
            "refined": float(np.median(err_ref[ok])),
        },
    }
    print(json.dumps(result, indent=2))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")


class _Subset:
    """The first scans of a recording, read through its own reader."""

    def __init__(self, seq, keep: np.ndarray):
        self.seq, self.keep = seq, keep
        self.root, self.radar_mount = seq.root, seq.radar_mount
        self.timestamps = seq.timestamps[keep]
        self.poses = seq.poses[keep]

    def __len__(self) -> int:
        return len(self.keep)

    def radar(self, i: int):
        return self.seq.radar(int(self.keep[i]))


if __name__ == "__main__":
    main()
