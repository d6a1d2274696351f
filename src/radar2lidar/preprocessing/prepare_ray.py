"""`prepare --ray`: the chunks of every sequence as Ray tasks, on a local instance or a cluster.

The same chunks, files and result as `prepare_sequence`, whose planning and assembly this
reuses. Workers compute a chunk's arrays and return them; the driver writes each chunk
atomically into the usual chunk folder as it arrives, so an interrupted run resumes from the
same files, and only the driver ever writes (the workers need only read the datasets, at the
same path on every node). A sequence is assembled as soon as its last chunk is in.
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

from radar2lidar.cluster import ray_session, run_tasks
from radar2lidar.config import RepresentationConfig
from radar2lidar.errors import DatasetError
from radar2lidar.io_utils import savez_atomic
from radar2lidar.preprocessing.prepare import (
    CHUNK_FRAMES,
    Log,
    Opener,
    SequenceJob,
    chunk_arrays,
    complete_sequence,
    default_log,
    interleaved,
    plan_sequence,
)
from radar2lidar.preprocessing.source import open_dataset_default


def prepare_on_ray(
    dataset_dirs: list[Path],
    out_dir: Path,
    cfg: RepresentationConfig,
    *,
    address: str | None = None,
    cpus: int | None = None,
    skip_bad_frames: bool = False,
    progress: bool = True,
    opener: Opener | None = None,
    log: Log | None = None,
    chunk_frames: int = CHUNK_FRAMES,
) -> list[Path]:
    """Prepare every sequence of `dataset_dirs` into `out_dir`; returns their .npz paths.

    `address` joins a running Ray cluster; None starts a local instance of `cpus` CPUs (None:
    every core). Up-to-date sequences are skipped before Ray starts.
    """
    out_dir = Path(out_dir)
    opener = opener or open_dataset_default
    say = default_log(log, progress)
    plans = [
        plan_sequence(
            Path(d),
            out_dir,
            cfg,
            opener,
            skip_bad_frames=skip_bad_frames,
            say=say,
            chunk_frames=chunk_frames,
        )
        for d in dataset_dirs
    ]
    paths = [p if isinstance(p, Path) else None for p in plans]
    jobs = {k: job for k, job in enumerate(plans) if isinstance(job, SequenceJob)}
    for k in [k for k, job in jobs.items() if not job.todo]:  # every chunk already finished
        paths[k] = complete_sequence(jobs.pop(k), cfg, skip_bad_frames, say)
    if jobs:
        with ray_session(address, cpus) as ray:
            slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
            _run(ray, jobs, slots, opener, cfg, skip_bad_frames, progress, say, paths)
    return [p for p in paths if p is not None]


def _run(
    ray: ModuleType,
    jobs: dict[int, SequenceJob],
    slots: int,
    opener: Opener,
    cfg: RepresentationConfig,
    skip_bad_frames: bool,
    progress: bool,
    say: Log,
    paths: list[Path | None],
) -> None:
    """Every chunk left as a task, sequence after sequence, each sequence's chunks interleaved
    over `slots` workers as the process pool orders them; one bar per sequence, all at once."""
    chunks = [(k, s, e) for k, job in jobs.items() for s, e in interleaved(job.todo, slots)]
    left = {k: len(job.todo) for k, job in jobs.items()}
    bars = {k: job.progress_bar(progress) for k, job in jobs.items()}

    def arrived(i: int, data: dict | tuple[str, str]) -> None:
        k, s, e = chunks[i]
        if isinstance(data, tuple):
            raise DatasetError(*data)
        job = jobs[k]
        savez_atomic(job.chunk_path(s, e), **data)
        bars[k].update(e - s)
        left[k] -= 1
        if not left[k]:
            bars.pop(k).close()
            paths[k] = complete_sequence(job, cfg, skip_bad_frames, say)

    calls = [(opener, jobs[k].dataset_dir, cfg, s, e, skip_bad_frames) for k, s, e in chunks]
    try:
        run_tasks(ray, chunk_arrays, calls, arrived)
    finally:
        for bar in bars.values():
            bar.close()
