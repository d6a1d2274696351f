"""Any lidar map and pair of real drives through it: simulate, prepare, (train,) evaluate."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from radar2lidar.config import Radar2LidarConfig
from radar2lidar.pipelines.map_drives import drive_pair
from radar2lidar.pipelines.stages import StageTimer, train_methods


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
