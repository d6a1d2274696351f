"""Pipeline stages shared by the demo and the paper protocol, each resumable and timed."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from radar2lidar.config import Radar2LidarConfig
from radar2lidar.io_utils import spawn_pool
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
    cfg: Radar2LidarConfig,
    sessions: Sequence[Path],
    out_dir: Path,
    progress: bool,
    openers: Sequence[Callable[[Path], Any] | None] | None = None,
) -> list[Path]:
    """Prepare every session (a no-op for sessions already prepared with this config);
    `openers` reads a session some other way than whole (for example a stretch of it)."""
    from radar2lidar.preprocessing.prepare import prepare_sequence

    workers = min(2, os.cpu_count() or 1)
    return [
        prepare_sequence(
            s, out_dir, cfg.representation, workers=workers, progress=progress, opener=o
        )
        for s, o in zip(sessions, openers or [None] * len(sessions), strict=True)
    ]


def train_methods(
    cfg: Radar2LidarConfig,
    train_paths: Sequence[Path],
    runs_dir: Path,
    timer: StageTimer,
    *,
    methods: Sequence[str] = TRAINING_METHODS,
    progress: bool = True,
    parallel: bool = False,
) -> dict[str, Path]:
    """Train (or resume, or reuse a finished run of) each method into runs_dir/<method>.

    `parallel` trains the runs in one process per core, each on one thread, as one stage: at
    the `cpu` preset's width a run gains only about 1.3x from a second thread, so two one-thread
    runs side by side finish sooner. The weights differ from a two-thread run's by float
    rounding (the thread count is recorded in each run's config).
    """
    from radar2lidar.training.trainer import train

    configs = {}
    for method in methods:
        run_cfg = cfg.model_copy(deep=True)
        run_cfg.training.method = method
        if parallel:
            run_cfg.training.num_threads = 1
        configs[method] = run_cfg
    todo = [m for m, c in configs.items() if not _finished(Path(runs_dir) / m, c)]
    if not parallel or len(todo) < 2:
        return {
            m: timer(
                f"train {m}",
                lambda c=c, m=m: train(
                    c, train_paths, Path(runs_dir) / m, resume=True, progress=progress
                ),
            )
            for m, c in configs.items()
        }
    workers = min(len(todo), os.cpu_count() or 1)

    def train_all() -> dict[str, Path]:
        with spawn_pool(workers) as pool:
            futures = {
                m: pool.submit(
                    train, c, list(train_paths), Path(runs_dir) / m, resume=True, progress=False
                )
                for m, c in configs.items()  # in order: the joint run, the longest, first
            }
            return {m: f.result() for m, f in futures.items()}

    return timer(f"train {', '.join(methods)} ({workers} processes)", train_all)


def _finished(run_dir: Path, cfg: Radar2LidarConfig) -> bool:
    """Whether `run_dir` already holds every epoch `cfg` asks for (training it is a no-op)."""
    from radar2lidar.model.checkpoint import latest_checkpoint

    ckpt = latest_checkpoint(run_dir)
    return ckpt is not None and int(ckpt.name.rsplit("_", 1)[1]) >= cfg.training.epochs


def make_logger(progress: bool) -> Callable[[str], None]:
    """Timestamped step lines on stderr, or nothing."""
    if not progress:
        return lambda s: None
    from rich.console import Console

    console = Console(stderr=True, log_path=False)
    return lambda s: console.log(s)
