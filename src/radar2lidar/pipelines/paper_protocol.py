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

from scipy.spatial import cKDTree

from radar2lidar.config import Radar2LidarConfig
from radar2lidar.geometry import distance_along
from radar2lidar.io_utils import write_json_atomic
from radar2lidar.pipelines.map_drives import MATCH_RADIUS, drive_pair
from radar2lidar.pipelines.splits import matching_stretch, subset
from radar2lidar.pipelines.stages import StageTimer, train_methods
from radar2lidar.preprocessing.store import load_prepared, save_prepared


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
    max_km: float | None = None,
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

    def drives(place: str, names: tuple[str, str]) -> list[Path]:
        files = [maps / place / f"poses_{n}.txt" for n in names]
        yaml = maps / place / "map.yaml"
        return drive_pair(cfg, yaml, files, out / place, timer, max_km=max_km, progress=progress)

    def scored(place: str, database: Path, query: Path) -> dict[str, Any]:
        results_dir = out / place / "results"
        return timer(
            f"evaluate {place}",
            lambda: evaluate(
                database, query, results_dir, cfg.evaluation, progress=progress, runs=models
            ),
        )

    seq01, seq07 = drives("oxford", ("seq01", "seq07"))
    train, database, query = split_database_query(seq01, seq07, out / "oxford", train_fraction)
    models = train_methods(cfg, [train], out / "runs", timer, progress=progress)
    results = {"oxford": scored("oxford", database, query)}
    k02, k01 = drives("kaist", ("kaist02", "kaist01"))
    results["kaist"] = scored("kaist", k02, k01)
    results["timings_s"] = timer.timings
    results["protocol"] = {
        "max_km": max_km,
        "train_fraction": train_fraction,
        "preset": cfg.preset,
        "stride": cfg.simulation.stride,
    }
    write_json_atomic(out / "paper_protocol.json", results)
    return results
