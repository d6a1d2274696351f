"""The paper's protocol (Yin et al. 2021, Sec. 4) on real maps and real multi-session drives.

The real Oxford and KAIST trajectories are re-driven in their real lidar maps with simulated
sensors. Oxford: train on the first part of seq01, then use the rest of seq01 as the database and
the same stretch of seq07 as the query, so no query place was seen in training. KAIST: 02 as the
database, 01 as the query, with the Oxford-trained models (the generalisation test).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from radar2lidar.config import Radar2LidarConfig
from radar2lidar.datasets.occupancy_map import load_pose_file
from radar2lidar.errors import DatasetError
from radar2lidar.geometry import distance_along
from radar2lidar.io_utils import write_json_atomic
from radar2lidar.pipelines.splits import matching_stretch, subset
from radar2lidar.pipelines.stages import (
    StageTimer,
    prepare_all,
    train_methods,
)
from radar2lidar.preprocessing.store import load_prepared, save_prepared

MATCH_RADIUS = 10.0  # metres: a query frame belongs to the database stretch within this
MAX_GAP_FRAMES = 20  # a pass along the reference stretch may leave it this long (junctions)


def crop_drives(
    pose_files: list[Path], max_km: float | None, stride: int, out_dir: Path
) -> list[Path]:
    """Strided copies of the drives, cut to the first drive's first `max_km` kilometres.

    Later drives keep their longest pass near that stretch, so a drive that starts elsewhere
    (KAIST 01 vs 02) still overlaps the reference instead of missing it.
    """
    drives = [load_pose_file(p)[::stride] for p in pose_files]
    ref = drives[0]
    if max_km is not None:
        along = distance_along(ref)
        ref = ref[: max(2, int(np.searchsorted(along, max_km * 1000.0)))]
    cropped = [ref]
    for other in drives[1:]:
        near = np.flatnonzero(matching_stretch(ref, other, np.ones(len(ref), bool), MATCH_RADIUS))
        if len(near) < 2:
            raise DatasetError(
                pose_files[len(cropped)], "never passes the reference drive's stretch"
            )
        # drives loop back to their start: keep the longest pass, not first-to-last match
        passes = np.split(near, np.flatnonzero(np.diff(near) > MAX_GAP_FRAMES) + 1)
        best = max(passes, key=len)
        cropped.append(other[best[0] : best[-1] + 1])
    paths = []
    for src, poses in zip(pose_files, cropped, strict=True):
        paths.append(Path(out_dir) / Path(src).name)
        paths[-1].parent.mkdir(parents=True, exist_ok=True)
        np.savetxt(paths[-1], poses, fmt="%.6f")
    return paths


def drive_pair(
    cfg: Radar2LidarConfig,
    map_yaml: Path,
    pose_files: list[Path],
    out: Path,
    timer: StageTimer,
    *,
    max_km: float | None,
    progress: bool,
) -> list[Path]:
    """Simulate and prepare drives in one map; returns one prepared file per drive."""
    from radar2lidar.simulation.api import simulate

    for p in [map_yaml, *pose_files]:
        if not Path(p).is_file():
            raise DatasetError(p, "not found")
    stride = cfg.simulation.stride
    cropped = crop_drives(pose_files, max_km, stride, out / "poses")
    # the crop already applied the stride: keep the real timing, and simulate one lidar scan
    # per kept radar frame (the submaps' 0.2 m motion skip would drop most of the others)
    rate = cfg.simulation.radar_rate_hz / stride
    sim = cfg.simulation.model_copy(
        update={
            "world": "map",
            "stride": 1,
            "radar_rate_hz": rate,
            "lidar_rate_hz": min(cfg.simulation.lidar_rate_hz, rate),
        }
    )
    sessions = timer(
        f"simulate {out.name}",
        lambda: simulate(
            sim, out / "simulation", map_yaml=map_yaml, pose_files=cropped, progress=progress
        ),
    )
    return timer(
        f"prepare {out.name}", lambda: prepare_all(cfg, sessions, out / "prepared", progress)
    )


def split_database_query(
    reference: Path, other: Path, out_dir: Path, train_fraction: float
) -> tuple[Path, Path, Path]:
    """Train on the first part of `reference`; its rest is the database; `other` on that stretch
    is the query. Returns (train, database, query) prepared paths."""
    ref, oth = load_prepared(reference), load_prepared(other)
    # split by distance driven, not frame count: real drives start with long stops
    along = distance_along(ref.poses)
    is_train = along < train_fraction * along[-1]
    query_mask = matching_stretch(ref.poses, oth.poses, ~is_train, MATCH_RADIUS)
    # a query frame near any training place is dropped, so no query place was seen in training
    to_train, _ = cKDTree(ref.poses[is_train, :2]).query(oth.poses[:, :2])
    query_mask &= to_train > MATCH_RADIUS
    paths = []
    for seq, mask, kind in (
        (ref, is_train, "train"),
        (ref, ~is_train, "database"),
        (oth, query_mask, "query"),
    ):
        part = subset(seq, mask, kind)
        paths.append(Path(out_dir) / f"{part.name}.npz")
        save_prepared(paths[-1], part)
    return paths[0], paths[1], paths[2]


def run_paper_protocol(
    maps: Path,
    out: Path,
    cfg: Radar2LidarConfig,
    *,
    max_km: float | None = 2.0,
    train_fraction: float = 0.5,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Oxford seq01/seq07 (trained) and KAIST 02/01 (not retrained); returns both metric sets."""
    from radar2lidar.pipelines.evaluate import evaluate

    maps, out = Path(maps), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg.save(out / "config.yaml")
    timer = StageTimer(9, log)
    ox = maps / "oxford"
    seq01, seq07 = drive_pair(
        cfg,
        ox / "map.yaml",
        [ox / "poses_seq01.txt", ox / "poses_seq07.txt"],
        out / "oxford",
        timer,
        max_km=max_km,
        progress=progress,
    )
    train, database, query = split_database_query(seq01, seq07, out / "oxford", train_fraction)
    models = train_methods(cfg, [train], out / "runs", timer, progress=progress)
    results = {
        "oxford": timer(
            "evaluate oxford",
            lambda: evaluate(
                database,
                query,
                out / "oxford" / "results",
                cfg.evaluation,
                progress=progress,
                runs=models,
            ),
        ),
    }
    ka = maps / "kaist"
    k02, k01 = drive_pair(
        cfg,
        ka / "map.yaml",
        [ka / "poses_kaist02.txt", ka / "poses_kaist01.txt"],
        out / "kaist",
        timer,
        max_km=max_km,
        progress=progress,
    )
    results["kaist"] = timer(
        "evaluate kaist",
        lambda: evaluate(
            k02, k01, out / "kaist" / "results", cfg.evaluation, progress=progress, runs=models
        ),
    )
    results["timings_s"] = timer.timings
    results["protocol"] = {
        "max_km": max_km,
        "train_fraction": train_fraction,
        "preset": cfg.preset,
        "stride": cfg.simulation.stride,
    }
    write_json_atomic(out / "paper_protocol.json", results)
    return results


def run_map_benchmark(
    map_yaml: Path,
    database: Path,
    query: Path,
    out: Path,
    cfg: Radar2LidarConfig,
    *,
    checkpoint: Path | None = None,
    max_km: float | None = None,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Any map and pair of drives. Without a checkpoint, trains all methods on the database
    drive first (so the database places were seen in training: the caller says so)."""
    from radar2lidar.pipelines.evaluate import evaluate

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg.save(out / "config.yaml")
    timer = StageTimer(3 if checkpoint else 6, log)
    db, q = drive_pair(
        cfg,
        Path(map_yaml),
        [Path(database), Path(query)],
        out,
        timer,
        max_km=max_km,
        progress=progress,
    )
    if checkpoint is not None:
        models = {"joint": Path(checkpoint)}
    else:
        models = train_methods(cfg, [db], out / "runs", timer, progress=progress)
    metrics = timer(
        "evaluate",
        lambda: evaluate(db, q, out / "results", cfg.evaluation, progress=progress, runs=models),
    )
    metrics["trained_on_database"] = checkpoint is None
    metrics["timings_s"] = timer.timings
    return metrics
