"""Pipeline stages shared by the demo and the paper protocol, each resumable and timed."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from radar2lidar.config import Radar2LidarConfig
from radar2lidar.vocabulary import TRAINING_METHODS


class StageTimer:
    """Logs '[k/n] name', runs the stage, and keeps its wall time for the report."""

    def __init__(self, total: int, log: Callable[[str], None]):
        self.total, self.log = total, log
        self.timings: dict[str, float] = {}

    def __call__(self, name: str, fn: Callable[[], Any]) -> Any:
        self.log(f"[{len(self.timings) + 1}/{self.total}] {name}")
        t0 = time.perf_counter()
        result = fn()
        self.timings[name] = round(time.perf_counter() - t0, 1)
        self.log(f"      {name}: {self.timings[name]:.1f} s")
        return result


def prepare_all(
    cfg: Radar2LidarConfig, sessions: Sequence[Path], out_dir: Path, progress: bool
) -> list[Path]:
    """Prepare every session (a no-op for sessions already prepared with this config)."""
    from radar2lidar.preprocessing.prepare import prepare_sequence

    workers = min(2, os.cpu_count() or 1)
    return [
        prepare_sequence(s, out_dir, cfg.representation, workers=workers, progress=progress)
        for s in sessions
    ]


def train_methods(
    cfg: Radar2LidarConfig,
    train_paths: Sequence[Path],
    runs_dir: Path,
    timer: StageTimer,
    *,
    methods: Sequence[str] = TRAINING_METHODS,
    progress: bool = True,
) -> dict[str, Path]:
    """Train (or resume, or reuse a finished run of) each method into runs_dir/<method>."""
    from radar2lidar.training.trainer import train

    runs = {}
    for method in methods:
        run_cfg = cfg.model_copy(deep=True)
        run_cfg.training.method = method
        runs[method] = timer(
            f"train {method}",
            lambda c=run_cfg, m=method: train(
                c, train_paths, Path(runs_dir) / m, resume=True, progress=progress
            ),
        )
    return runs


def make_logger(progress: bool) -> Callable[[str], None]:
    """Timestamped step lines on stderr, or nothing."""
    if not progress:
        return lambda s: None
    from rich.console import Console

    console = Console(stderr=True, log_path=False)
    return lambda s: console.log(s)
