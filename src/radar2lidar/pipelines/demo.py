"""The one-command demo: simulate a town, prepare it, train all methods, evaluate, report.

Every stage is resumable: re-running the demo on the same directory reuses finished sessions,
prepared files and training runs, and re-does only what is missing.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from radar2lidar.config import Radar2LidarConfig
from radar2lidar.io_utils import locks_output, write_json_atomic
from radar2lidar.pipelines.splits import split_by_region
from radar2lidar.pipelines.stages import (
    StageTimer,
    prepare_all,
    train_methods,
)


@locks_output
def run_demo(
    out: Path,
    cfg: Radar2LidarConfig,
    *,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run the whole mission into `out`; returns the evaluation metrics plus stage timings.

    The town is split across its longest extent: both sessions' frames on one side train the
    models, and the other side (beyond a gap) is the database (session 0) and query (session 1)
    for evaluation, so no evaluated place was seen in training.
    """
    from radar2lidar.pipelines.evaluate import evaluate
    from radar2lidar.simulation.api import simulate

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg.save(out / "config.yaml")
    timer = StageTimer(6, log)
    sessions = timer(
        "simulate", lambda: simulate(cfg.simulation, out / "simulation", progress=progress)
    )
    prepared = timer("prepare", lambda: prepare_all(cfg, sessions, out / "prepared", progress))
    train_paths, test_paths = split_by_region(prepared, out / "splits")
    runs = train_methods(cfg, train_paths, out / "runs", timer, progress=progress)
    metrics = timer(
        "evaluate",
        lambda: evaluate(
            test_paths[0],
            test_paths[1],
            out / "results",
            cfg.evaluation,
            progress=progress,
            runs=runs,
        ),
    )
    metrics["timings_s"] = timer.timings
    write_json_atomic(out / "timings.json", timer.timings)
    return metrics
