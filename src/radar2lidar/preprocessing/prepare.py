"""The prepare pipeline: a dataset directory -> one prepared .npz of scan contexts per sequence.

Frames are processed in fixed chunks of `CHUNK_FRAMES` radar frames. Each chunk is written
atomically to `.<name>.chunks/<key>/` beside the output, where the key combines the
representation config hash, a fingerprint of the source's timestamps and poses, and the chunk
size; an interrupted run resumes from the finished chunks, and chunks made under any other key
are deleted rather than reused. Workers (processes) each open the dataset themselves, so nothing
large crosses process boundaries (`prepare_ray` runs the same chunks as Ray tasks, the
driver writing them). The final file records the config hash and source fingerprint:
re-running with both unchanged does nothing.
"""

from __future__ import annotations

import concurrent.futures as cf
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from radar2lidar.config import RepresentationConfig
from radar2lidar.datasets.base import Sequence
from radar2lidar.errors import DatasetError
from radar2lidar.io_utils import savez_atomic, spawn_pool, write_text_atomic
from radar2lidar.preprocessing.polar_images import (
    lidar_scan_context,
    quantise,
    radar_scan_context,
)
from radar2lidar.preprocessing.source import (
    open_dataset_default,
    sequence_fingerprint,
    validate_sequence,
)
from radar2lidar.preprocessing.store import UNREADABLE, PreparedSequence, save_prepared
from radar2lidar.preprocessing.submaps import SubmapAccumulator, SubmapPlan, plan_submaps

CHUNK_FRAMES = 128
Opener = Callable[[Path], Sequence]
Log = Callable[[str], None]


# One opened dataset per worker process, so a worker that runs many chunks opens it once
# (the main process always opens afresh, so an edited dataset is never served from here).
_OPENED: dict[tuple[str, str], tuple[Sequence, SubmapPlan]] = {}
_KEY_CACHE: dict[int, np.ndarray] = {}  # the worker's last chunk's keyframe voxels


def _opened(opener: Opener, path: Path, cfg: RepresentationConfig) -> tuple[Sequence, SubmapPlan]:
    key = (f"{opener.__module__}.{opener.__qualname__}:{path}", cfg.digest())
    if key not in _OPENED:
        _OPENED.clear()
        _KEY_CACHE.clear()
        seq = opener(path)
        validate_sequence(seq)
        _OPENED[key] = (seq, plan_submaps(seq, cfg))
    return _OPENED[key]


def compute_chunk(
    seq: Sequence,
    plan: SubmapPlan,
    cfg: RepresentationConfig,
    start: int,
    end: int,
    skip_bad_frames: bool,
    on_frame: Callable[[int], object] | None = None,
    key_cache: dict[int, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """Scan contexts of radar frames [start, end); bad frames raise unless skipped.

    Pass the same `key_cache` to consecutive chunks to voxelise their shared keyframes once.
    """
    n = end - start
    radar_sc = np.zeros((n, cfg.rings, cfg.sectors), np.uint8)
    lidar_sc = np.zeros((n, cfg.rings, cfg.sectors), np.uint8)
    valid = np.ones(n, bool)
    problems: list[str] = []
    frames = np.arange(start, end)
    acc = SubmapAccumulator(seq, cfg, plan, frames, key_cache)
    for j, i in enumerate(frames):
        try:
            if plan.window_size(int(i)) == 0:
                raise DatasetError(
                    seq.root,
                    f"radar frame {i} (t={int(seq.timestamps[i])} us): no lidar scan within "
                    f"{cfg.submap_max_distance} m and {cfg.submap_max_yaw_deg} deg of its pose",
                )
            radar_sc[j] = quantise(radar_scan_context(seq.radar(int(i)), cfg))
            lidar_sc[j] = lidar_scan_context(acc.submap(int(i)), cfg)
        except DatasetError as e:
            if not skip_bad_frames:
                raise
            valid[j] = False
            problems.append(e.problem)
        if on_frame is not None:
            on_frame(1)
    return {
        "radar_sc": radar_sc,
        "lidar_sc": lidar_sc,
        "valid": valid,
        "problems": np.array(problems if problems else [""], dtype=str),
    }


def chunk_arrays(
    opener: Opener,
    path: Path,
    cfg: RepresentationConfig,
    start: int,
    end: int,
    skip_bad_frames: bool,
) -> dict[str, np.ndarray] | tuple[str, str]:
    """Worker side of one chunk: its arrays, or (path, problem) of a DatasetError (which does
    not pickle). Ray tasks return the arrays for the driver to write."""
    try:
        seq, plan = _opened(opener, path, cfg)
        return compute_chunk(seq, plan, cfg, start, end, skip_bad_frames, key_cache=_KEY_CACHE)
    except DatasetError as e:
        return (str(e.path), e.problem)


def _chunk_task(
    opener: Opener,
    path: Path,
    cfg: RepresentationConfig,
    start: int,
    end: int,
    skip_bad_frames: bool,
    chunk_path: Path,
) -> tuple[str, str] | None:
    """Process-pool entry point: computes one chunk and writes it (see `chunk_arrays`)."""
    data = chunk_arrays(opener, path, cfg, start, end, skip_bad_frames)
    if isinstance(data, tuple):
        return data
    savez_atomic(chunk_path, **data)
    return None


def _chunk_name(start: int, end: int) -> str:
    return f"frames_{start:07d}_{end:07d}.npz"


def _load_chunk(path: Path, n: int, cfg: RepresentationConfig) -> dict[str, np.ndarray] | None:
    """A finished chunk, or None when it is missing or unreadable (then it is recomputed)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in ("radar_sc", "lidar_sc", "valid", "problems")}
    except UNREADABLE:
        return None
    if data["radar_sc"].shape != (n, cfg.rings, cfg.sectors) or data["valid"].shape != (n,):
        return None
    return data


def _stored_header(path: Path) -> tuple[str, str, int] | None:
    """(config hash, source fingerprint, frame count) of an existing prepared file."""
    try:
        with np.load(path, allow_pickle=False) as z:
            digest = str(z["source_digest"]) if "source_digest" in z.files else ""
            return str(z["config_hash"]), digest, len(z["timestamps"])
    except UNREADABLE:
        return None


def _is_up_to_date(
    out: Path, digest: str, fingerprint: str, n: int, skip_bad_frames: bool, say: Log
) -> bool:
    """Whether `out` already holds this config's preparation of this source; otherwise says why
    it is recomputed. A file that skipped bad frames is redone when skipping is not allowed."""
    header = _stored_header(out) if out.exists() else None
    if header is not None and header[:2] == (digest, fingerprint):
        if skip_bad_frames or header[2] == n:
            say(f"{out} is up to date (config {digest}); nothing to do")
            return True
        say(f"{out} lacks {n - header[2]} skipped bad frames; recomputing without skipping")
    elif header is None and out.exists():
        say(f"{out} is unreadable or not a prepared file; recomputing it")
    elif header is not None:
        what = "config" if header[0] != digest else "source data"
        say(f"{out} was prepared with a different {what} ({header[0]}); recomputing with {digest}")
    return False


def _fresh_chunk_dir(chunk_root: Path, key: str, say: Log) -> Path:
    """`chunk_root/key`, created, after deleting chunks kept under any other key: they were made
    with another config, source or chunk size and must never be mixed in."""
    chunk_dir = chunk_root / key
    if chunk_root.is_dir():
        for stale in sorted(p for p in chunk_root.iterdir() if p != chunk_dir):
            say(f"discarding chunks made with another config or source: {stale.name}")
            shutil.rmtree(stale, ignore_errors=True)
    chunk_dir.mkdir(parents=True, exist_ok=True)
    return chunk_dir


@dataclass(frozen=True)
class SequenceJob:
    """One sequence still to prepare: its source, submap plan, chunks, and the chunks left
    (those not already finished in `chunk_dir` by an interrupted run)."""

    dataset_dir: Path
    out: Path
    seq: Sequence
    plan: SubmapPlan
    fingerprint: str
    spans: list[tuple[int, int]]
    chunk_dir: Path
    todo: list[tuple[int, int]]

    def chunk_path(self, start: int, end: int) -> Path:
        return self.chunk_dir / _chunk_name(start, end)

    def progress_bar(self, progress: bool) -> tqdm:
        """The sequence's bar in frames, starting at the frames of its finished chunks."""
        n = len(self.seq)
        return tqdm(
            total=n,
            initial=n - sum(e - s for s, e in self.todo),
            unit="frame",
            desc=f"prepare {self.seq.name}",
            disable=not progress,
        )


def plan_sequence(
    dataset_dir: Path,
    out_dir: Path,
    cfg: RepresentationConfig,
    opener: Opener,
    *,
    skip_bad_frames: bool,
    say: Log,
    chunk_frames: int = CHUNK_FRAMES,
) -> SequenceJob | Path:
    """The work left to prepare one sequence, or its prepared file when that is up to date."""
    seq = opener(dataset_dir)
    validate_sequence(seq)
    name, n = seq.name, len(seq)
    out = out_dir / f"{name}.npz"
    digest, fingerprint = cfg.digest(), sequence_fingerprint(seq)
    if _is_up_to_date(out, digest, fingerprint, n, skip_bad_frames, say):
        _finish(out_dir, name, cfg)  # a run stopped after the .npz left these undone
        return out
    plan = plan_submaps(seq, cfg)  # cheap; fails early on missing or inconsistent lidar
    chunk_root = out_dir / f".{name}.chunks"
    chunk_dir = _fresh_chunk_dir(chunk_root, f"{digest}-{fingerprint}-c{chunk_frames}", say)
    spans = [(s, min(s + chunk_frames, n)) for s in range(0, n, chunk_frames)]
    done = {sp for sp in spans if _load_chunk(chunk_dir / _chunk_name(*sp), sp[1] - sp[0], cfg)}
    if done:
        say(f"resuming {name}: reusing {len(done)} of {len(spans)} finished chunks")
    todo = [sp for sp in spans if sp not in done]
    return SequenceJob(dataset_dir, out, seq, plan, fingerprint, spans, chunk_dir, todo)


def _assemble(
    job: SequenceJob, cfg: RepresentationConfig, skip_bad_frames: bool
) -> tuple[PreparedSequence, list[str]] | None:
    """The prepared sequence from its finished chunks, bad frames dropped, and their problems;
    None where a chunk cannot be read back.

    Bad frames are an error unless skipped, and always when no frame is left.
    """
    parts = [_load_chunk(job.chunk_path(s, e), e - s, cfg) for s, e in job.spans]
    if any(p is None for p in parts):
        return None
    valid = np.concatenate([p["valid"] for p in parts])  # type: ignore[index]
    problems = [str(m) for p in parts for m in p["problems"] if str(m)]  # type: ignore[index]
    if not valid.all() and not skip_bad_frames:
        raise DatasetError(job.dataset_dir, f"{(~valid).sum()} bad frames, first: {problems[0]}")
    if not valid.any():
        raise DatasetError(job.dataset_dir, f"every frame is bad, first: {problems[0]}")
    keep = np.flatnonzero(valid)
    prepared = PreparedSequence(
        name=job.seq.name,
        source=str(job.dataset_dir.resolve()),
        timestamps=np.asarray(job.seq.timestamps, np.int64)[keep],
        poses=np.asarray(job.seq.poses, np.float64)[keep],
        radar_sc=np.concatenate([p["radar_sc"] for p in parts])[keep],  # type: ignore[index]
        lidar_sc=np.concatenate([p["lidar_sc"] for p in parts])[keep],  # type: ignore[index]
        config=cfg,
        frame_index=keep.astype(np.int64),
        source_digest=job.fingerprint,
    )
    return prepared, problems


def complete_sequence(
    job: SequenceJob, cfg: RepresentationConfig, skip_bad_frames: bool, say: Log
) -> Path:
    """Once every chunk is finished: the prepared file from them, its yaml, no chunks left.

    prepare takes no lock, so another run into the same folder may have finished the file and
    removed the chunks first; its file is then the result.
    """
    assembled = _assemble(job, cfg, skip_bad_frames)
    if assembled is None:
        if _finished_by_another_run(job, cfg, skip_bad_frames, say):
            return job.out
        raise DatasetError(job.chunk_dir, "a finished chunk could not be read back; run again")
    prepared, problems = assembled
    save_prepared(job.out, prepared)
    _finish(job.out.parent, job.seq.name, cfg)
    if problems:
        say(f"skipped {len(problems)} bad frames of {job.seq.name}; first: {problems[0]}")
    say(f"wrote {job.out}: {len(prepared.frame_index)} frames")
    return job.out


def _finished_by_another_run(
    job: SequenceJob, cfg: RepresentationConfig, skip_bad_frames: bool, say: Log
) -> bool:
    """Whether another run into the same folder has finished `job`'s file (prepare takes no
    lock); the chunks this run wrote meanwhile are then removed."""
    n = len(job.seq)
    if not _is_up_to_date(job.out, cfg.digest(), job.fingerprint, n, skip_bad_frames, say):
        return False
    _finish(job.out.parent, job.seq.name, cfg)
    return True


def default_log(log: Log | None, progress: bool) -> Log:
    """Where one-line status messages go: `log`, else above the progress bars, else nowhere."""
    return log or (tqdm.write if progress else (lambda _m: None))


def prepare_sequence(
    dataset_dir: Path,
    out_dir: Path,
    cfg: RepresentationConfig,
    *,
    workers: int = 1,
    skip_bad_frames: bool = False,
    progress: bool = True,
    opener: Opener | None = None,
    log: Log | None = None,
    chunk_frames: int = CHUNK_FRAMES,
) -> Path:
    """Prepare one sequence into `out_dir/<name>.npz` (+ `<name>.yaml`) and return the .npz path.

    `opener` maps the directory to a Sequence (default: the readers' `open_dataset`); it must be
    a module-level function when `workers > 1`. `log` receives one-line status messages.
    """
    dataset_dir, out_dir = Path(dataset_dir), Path(out_dir)
    opener = opener or open_dataset_default
    say = default_log(log, progress)
    job = plan_sequence(
        dataset_dir,
        out_dir,
        cfg,
        opener,
        skip_bad_frames=skip_bad_frames,
        say=say,
        chunk_frames=chunk_frames,
    )
    if isinstance(job, Path):
        return job
    bar = job.progress_bar(progress)
    try:
        _run_chunks(opener, job, cfg, skip_bad_frames, workers, bar)
    except OSError:  # a chunk written while another run removed the finished file's chunks
        if not _finished_by_another_run(job, cfg, skip_bad_frames, say):
            raise
        return job.out
    finally:
        bar.close()
    return complete_sequence(job, cfg, skip_bad_frames, say)


def _finish(out_dir: Path, name: str, cfg: RepresentationConfig) -> None:
    """After `<name>.npz`: its `<name>.yaml` (unless already there) and no chunks left."""
    yaml_path, text = out_dir / f"{name}.yaml", _config_yaml(cfg)
    try:
        current = yaml_path.read_text()
    except (OSError, ValueError):
        current = None
    if current != text:
        write_text_atomic(yaml_path, text)
    shutil.rmtree(out_dir / f".{name}.chunks", ignore_errors=True)


def _config_yaml(cfg: RepresentationConfig) -> str:
    import yaml

    return yaml.safe_dump({"representation": cfg.model_dump(mode="json")}, sort_keys=False)


def interleaved(todo: list[tuple[int, int]], groups: int) -> list[tuple[int, int]]:
    """Submission order that tends to hand each worker a run of consecutive chunks (the pool
    is FIFO), so its keyframe cache carries over: [0, m, 1, m + 1, ...] for two workers."""
    bounds = np.linspace(0, len(todo), groups + 1).round().astype(int)
    runs = [todo[a:b] for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    return [run[i] for i in range(max(map(len, runs))) for run in runs if i < len(run)]


def _run_chunks(
    opener: Opener,
    job: SequenceJob,
    cfg: RepresentationConfig,
    skip_bad_frames: bool,
    workers: int,
    bar: tqdm,
) -> None:
    todo = job.todo
    if not todo:
        return
    if workers <= 1 or len(todo) == 1:
        cache: dict[int, np.ndarray] = {}
        for s, e in todo:
            data = compute_chunk(
                job.seq, job.plan, cfg, s, e, skip_bad_frames, on_frame=bar.update, key_cache=cache
            )
            savez_atomic(job.chunk_path(s, e), **data)
        return
    workers = min(workers, len(todo))
    path = job.dataset_dir
    with spawn_pool(workers) as pool:
        futures = {
            pool.submit(
                _chunk_task, opener, path, cfg, s, e, skip_bad_frames, job.chunk_path(s, e)
            ): (s, e)
            for s, e in interleaved(todo, workers)
        }
        try:
            for fut in cf.as_completed(futures):
                failure = fut.result()
                if failure is not None:
                    raise DatasetError(*failure)
                s, e = futures[fut]
                bar.update(e - s)
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise


__all__ = [
    "CHUNK_FRAMES",
    "compute_chunk",
    "prepare_sequence",
    "sequence_fingerprint",
    "validate_sequence",
]
