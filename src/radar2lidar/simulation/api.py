"""`simulate`: worlds, sessions and sensors put together, one atomic dataset folder per session."""

from __future__ import annotations

import contextlib
import functools
import json
import os
from collections.abc import Iterator, Sequence
from concurrent.futures import Executor
from pathlib import Path

from tqdm import tqdm

from radar2lidar.cluster import RayTarget, TaskBar, ray_session, run_tasks
from radar2lidar.config import SimulationConfig
from radar2lidar.errors import DatasetError
from radar2lidar.io_utils import (
    atomic_directory,
    json_default,
    locks_output,
    spawn_pool,
    write_json_atomic,
)
from radar2lidar.simulation.jobs import SessionJob, map_jobs, town_jobs
from radar2lidar.simulation.writers import WRITERS


def _as_json(obj: dict) -> dict:
    """obj as it reads back from a JSON file (tuples become lists), so records compare equal."""
    return json.loads(json.dumps(obj, default=json_default))


def _finished_session(folder: Path, record: dict) -> dict | None:
    """The summary of a session already in `folder` made from exactly `record`, else None.

    Sessions are written atomically, so a folder with a session.json is complete; one made with
    other settings or inputs (or an unreadable record) is simulated again.
    """
    try:
        saved = json.loads((folder / "session.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(saved, dict) or any(saved.get(k) != v for k, v in record.items()):
        return None
    return {k: v for k, v in saved.items() if k not in record}


def _simulate_into(
    final: Path,
    cfg: SimulationConfig,
    job: SessionJob,
    record: dict,
    progress: bool,
    position: int,
    lidar_apart: bool = False,
    threads: int | None = None,
    tally: object | None = None,
) -> dict:
    """Simulate one job into `final` atomically, with its record; returns its summary. A Ray
    task is given a `tally` for its progress, which the driver draws. `threads` caps the
    compiled kernels' threads (sessions that already fill the cores gain nothing from more)."""
    if threads is not None:
        import numba

        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    from radar2lidar.simulation.session_run import simulate_session

    bar_class = None if tally is None else functools.partial(TaskBar, tally)
    with atomic_directory(final) as tmp:
        summary = simulate_session(
            tmp,
            cfg,
            job.spec,
            job.world,
            job.actors,
            job.drive,
            progress=progress,
            position=position,
            bar_class=bar_class,
            lidar_apart=lidar_apart,
        )
        write_json_atomic(tmp / "session.json", {**record, **summary})
    return summary


def _session_folder(out: Path, index: int) -> Path:
    return out / f"session_{index:02d}"


def _import_sensors() -> None:
    """A pool worker's first task: the compiled sensors, imported while the jobs are built."""
    import radar2lidar.simulation.session_run  # noqa: F401


@contextlib.contextmanager
def _early_pool(unrecorded: int, cores: int, ray: RayTarget | None) -> Iterator[Executor | None]:
    """The sessions' process pool, started before the jobs are built, so that its workers start
    and import the sensors (about a second) while this process makes the world. Sized by the
    sessions without a record yet, so a resumed run starts none; None where at most one session
    is to run, or the sessions run on Ray."""
    n = min(unrecorded, cores)
    if ray is not None or n < 2:
        yield None
        return
    with spawn_pool(n) as pool:
        for _ in range(n):  # each submission starts a worker while none is idle
            pool.submit(_import_sensors)
        yield pool


def _records(cfg_json: dict, jobs: list[SessionJob]) -> list[dict]:
    """What each session is made from, as its session.json keeps it, to tell a finished session
    from a stale one."""
    # Session k does not depend on how many follow it, so asking for more sessions keeps these;
    # `towns` is read by `pretrain` only, and an unrandomised original radar in a grid town is
    # the world of before these settings existed, and so is a map world with no parked cars, so
    # none of them makes older sessions look stale.
    as_before = {
        "radar_randomise": False,
        "radar_model": "original",
        "town_kind": "grid",
        "map_parking": 0.0,
    }
    settings = {
        k: v
        for k, v in cfg_json.items()
        if k not in ("sessions", "towns") and not (k in as_before and as_before[k] == v)
    }
    return [
        _as_json({"config": settings, "spec": job.spec.describe(), **job.inputs}) for job in jobs
    ]


def _run_sessions(
    args: list[tuple], cores: int, ray: RayTarget | None, pool: Executor | None, progress: bool
) -> list[dict]:
    """`_simulate_into(*a)` for each of `args`: on Ray, in this process, or one process per
    session (a session runs on about one core: its numba kernels and writer thread use 1.25;
    sessions are independent, seeded by their own spec)."""
    if ray is not None and args:
        with ray_session(*ray) as session:
            return run_tasks(session, _simulate_into, args, bars=progress)
    workers = min(len(args), cores)
    if workers <= 1:
        return [_simulate_into(*a) for a in args]
    if pool is not None:
        return list(pool.map(_simulate_into, *zip(*args, strict=True)))
    with spawn_pool(workers) as late:  # sessions whose records were stale
        return list(late.map(_simulate_into, *zip(*args, strict=True)))


@locks_output
def simulate(
    cfg: SimulationConfig,
    out: Path,
    *,
    map_yaml: Path | None = None,
    pose_files: Sequence[Path] = (),
    progress: bool = True,
    workers: int | None = None,
    ray: RayTarget | None = None,
) -> list[Path]:
    """Simulate `cfg.sessions` drives of one town (or one drive per pose file in a map).

    Writes `out/session_00`, ... (each atomically: a crash leaves no complete-looking folder),
    `out/world.json` (everything needed to reproduce the run) and returns the session folders.
    A session folder already made with the same settings and inputs is kept, so an interrupted
    run resumes with the missing sessions. Sessions run in parallel processes, `workers` at
    once (None: one per core), or as Ray tasks given `ray` (cluster address, local CPUs; see
    `cluster.ray_target`), each writing its own folder; the output depends on neither. With at
    least two cores per session, a session of `session_run.LIDAR_APART_MIN_FRAMES` lidar scans
    or more runs its lidar in a process beside its radar.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    writer_cls = WRITERS[cfg.layout]
    if hasattr(writer_cls, "check_installed"):  # here: a worker's error would not pickle
        writer_cls.check_installed()
    description: dict = {
        "config": cfg.model_dump(mode="json"),
        "layout": cfg.layout,
        "reader_offset_xy": writer_cls.reader_offset,
        "utm_origin": writer_cls.utm_origin,
        "base_height": writer_cls.base_height,
    }
    is_map = map_yaml is not None or cfg.world == "map"
    if is_map and map_yaml is None:
        raise DatasetError(out, "world 'map' needs a map.yaml (--map)")
    cores = workers or os.cpu_count() or 1
    expected = len(pose_files) if is_map else cfg.sessions
    unrecorded = sum(
        not (_session_folder(out, k) / "session.json").is_file() for k in range(expected)
    )
    with _early_pool(unrecorded, cores, ray) as pool:
        jobs, description["world"] = (
            map_jobs(cfg, map_yaml, pose_files) if is_map else town_jobs(cfg)
        )
        finals = [_session_folder(out, job.spec.index) for job in jobs]
        records = _records(description["config"], jobs)
        summaries = [_finished_session(f, r) for f, r in zip(finals, records, strict=True)]
        todo = [k for k, summary in enumerate(summaries) if summary is None]
        if progress:
            for k in set(range(len(jobs))) - set(todo):
                tqdm.write(f"{finals[k].name}: already simulated with these settings, kept")
        # A core that no session would use runs a session's lidar beside its radar. Sessions
        # that fill the cores all along (as many as the workers, or a multiple) run their kernels
        # on their share of threads: 15 % less wall on the demo's town. A session left to run
        # alone at the end keeps every thread; a Ray task has one CPU.
        apart = ray is None and cores >= 2 * len(todo)
        n_workers = max(1, min(len(todo), cores))
        even = n_workers > 1 and len(todo) % n_workers == 0
        threads = 1 if ray is not None else max(1, cores // n_workers) if even else None
        args = [
            (finals[k], cfg, jobs[k], records[k], progress, (1 + apart) * pos, apart, threads)
            for pos, k in enumerate(todo)
        ]
        for k, summary in zip(todo, _run_sessions(args, cores, ray, pool, progress), strict=True):
            summaries[k] = summary
    description["sessions"] = [
        {"path": f.name, "spec": job.spec.describe(), **summary}
        for f, job, summary in zip(finals, jobs, summaries, strict=True)
    ]
    write_json_atomic(out / "world.json", description)
    return finals
