"""The one-command demo: simulate a town, prepare it, train all methods, evaluate, report.

Every stage is resumable: re-running the demo on the same directory reuses finished sessions,
prepared files and training runs, and re-does only what is missing.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from radar2lidar.config import Radar2LidarConfig
from radar2lidar.experiments.splits import split_by_region
from radar2lidar.io_utils import write_json_atomic

METHODS = ("joint", "disco-radar", "disco-lidar")


def _sessions(sim_dir: Path) -> list[Path]:
    return sorted(p for p in sim_dir.glob("session_*") if p.is_dir())


def simulate_once(cfg: Radar2LidarConfig, sim_dir: Path, progress: bool) -> list[Path]:
    """Simulate unless every session is already there (sessions are written atomically)."""
    from radar2lidar.simulation import simulate

    existing = _sessions(sim_dir)
    if len(existing) >= cfg.simulation.sessions:
        return existing[: cfg.simulation.sessions]
    return simulate(cfg.simulation, sim_dir, progress=progress)


def train_method(
    cfg: Radar2LidarConfig, method: str, train_paths: list[Path], runs: Path, progress: bool
) -> Path:
    from radar2lidar.training.trainer import train

    run_cfg = cfg.model_copy(deep=True)
    run_cfg.training.method = method
    return train(run_cfg, train_paths, runs / method, resume=True, progress=progress)


def run_demo(
    out: Path,
    cfg: Radar2LidarConfig,
    *,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run the whole mission into `out`; returns the evaluation metrics plus stage timings."""
    from radar2lidar.evaluation.pipeline import evaluate
    from radar2lidar.preprocessing.prepare import prepare_sequence

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg.save(out / "config.yaml")
    timings: dict[str, float] = {}

    def stage(name: str, fn: Callable[[], Any]) -> Any:
        log(f"[{len(timings) + 1}/6] {name}")
        t0 = time.perf_counter()
        result = fn()
        timings[name] = time.perf_counter() - t0
        log(f"      {name} took {timings[name]:.1f} s")
        return result

    sessions = stage("simulate", lambda: simulate_once(cfg, out / "simulation", progress))
    workers = min(2, os.cpu_count() or 1)
    prepared = stage(
        "prepare",
        lambda: [
            prepare_sequence(
                s, out / "prepared", cfg.representation, workers=workers, progress=progress
            )
            for s in sessions
        ],
    )
    train_paths, test_paths = split_by_region(prepared, out / "splits")
    runs: dict[str, Path] = {}
    for method in METHODS:
        runs[method] = stage(
            f"train {method}",
            lambda m=method: train_method(cfg, m, train_paths, out / "runs", progress),
        )
    metrics = stage(
        "evaluate",
        lambda: evaluate(
            test_paths[0],
            test_paths[1],
            out / "results",
            cfg.evaluation,
            joint=runs["joint"],
            disco_radar=runs["disco-radar"],
            disco_lidar=runs["disco-lidar"],
            progress=progress,
            loop_closure=True,
        ),
    )
    metrics["timings_s"] = timings
    write_json_atomic(out / "timings.json", timings)
    return json.loads(json.dumps(metrics, default=str))
