"""Kill a command at a seeded random moment, resume it, and compare with an uninterrupted run.

Shared by tests/test_crash_resume.py (a few rounds per command) and benchmarks/crash_resume.py
(many). Each command runs as a CLI subprocess in its own process group; only its main process
is SIGKILLed (as the OOM killer does), so workers it started must die with it. After each kill,
every file under a finished name must read back complete with the project's readers (a file in
a hidden path, `.name.*.tmp`, `.name.*.partial`, `.lock`, `.x.chunks/`, is a temporary by name);
after the resume, the output must equal the uninterrupted run's, timing fields aside, with no
temporary left behind. A kill counts only when it lands mid-work, once the output folder holds
something: a kill during start-up leaves nothing to resume, so the round is retried.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from fnmatch import fnmatch
from pathlib import Path

import numpy as np

# fields that hold durations; everything else must match exactly
TIMING_KEYS = frozenset({"seconds", "timings", "timings_s", "speed_scans_per_s"})
TIMING_FILES = frozenset({"timings.json"})  # the whole file is durations
# one thread per process: on a shared 2-core machine, oversubscribed torch threads are 4x slower
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}


@dataclass
class Command:
    name: str
    args: list[str]  # after `radar2lidar`, with OUT for the output folder
    resume: list[str] = field(default_factory=list)  # added when re-running after a kill
    evolving: tuple[str, ...] = ()  # globs of files a kill may leave at an earlier finished state


def cli(args: list[str]) -> list[str]:
    return [sys.executable, "-m", "radar2lidar.cli.main", *args]


def make_commands(work: Path) -> dict[str, Command]:
    """Small inputs in `work` and the commands that run on them (a few seconds each)."""
    sys.path.insert(0, str(Path(__file__).parent))
    from preprocessing_util import write_mulran_scene
    from training_util import tiny_config, write_prepared_sessions

    from radar2lidar.training.trainer import train

    work.mkdir(parents=True, exist_ok=True)
    drive = work / "drive"
    if not drive.exists():
        write_mulran_scene(drive, frames=24)
    prepared = work / "prepared"
    if not prepared.exists():
        write_prepared_sessions(prepared, frames_per_session=40)
    db, q = sorted(str(p) for p in prepared.glob("*.npz"))
    drive_db = work / "drive_prepared" / f"{drive.name}.npz"
    if not drive_db.exists():  # localize's database: the drive itself, prepared
        from radar2lidar.config import load_config
        from radar2lidar.preprocessing.prepare import prepare_sequence

        rep = load_config("cpu").representation
        prepare_sequence(drive, drive_db.parent, rep, progress=False)
    run = work / "run"
    if not run.exists():
        train(tiny_config("joint", "training.epochs=1"), [Path(db), Path(q)], run, progress=False)
    sets = {  # the smallest settings the other tests use, as --set options
        "train": "model.base_channels=4 training.batch_size=4 training.triplets_per_epoch=8 "
        "training.num_threads=1 training.epochs=3",
        "demo": "simulation.route_length=200 simulation.lidar_columns=360 training.epochs=1 "
        "training.triplets_per_epoch=16 training.batch_size=8 model.base_channels=4 "
        "training.bn_recalibration_batches=1 evaluation.pr_top_k=20",
        "simulate": "simulation.route_length=300 simulation.lidar_columns=360",
    }
    opts = {k: [a for s in v.split() for a in ("--set", s)] for k, v in sets.items()}
    town = _words("--preset cpu --world town --sessions 2 --seed 0 --max-frames 6")
    train_args = ["train", "--preset", "cpu", "--out", "OUT", "--train", db, "--train", q]
    evaluate_args = ["evaluate", "--database", db, "--query", q, "--checkpoint", str(run)]
    return {
        "simulate": Command(
            "simulate", ["simulate", *town, *opts["simulate"], "--no-progress", "--out", "OUT"]
        ),
        "prepare": Command("prepare", ["prepare", str(drive), "--out", "OUT", "--no-progress"]),
        "train": Command(
            "train",
            [*train_args, "--no-progress", *opts["train"]],
            resume=["--resume"],
            evolving=("metrics.csv",),
        ),
        "evaluate": Command("evaluate", [*evaluate_args, "--out", "OUT", "--no-progress"]),
        "localize": Command(
            "localize",
            [
                "localize",
                str(drive),
                "--database",
                str(drive_db),
                "--sequence",
                "3",
                "--out",
                "OUT",
                "--no-progress",
            ],
        ),  # fmt: skip
        "demo": Command(
            "demo",
            ["demo", "--out", "OUT", "--quiet", *opts["demo"]],
            evolving=("runs/*/metrics.csv",),
        ),
    }


def _words(s: str) -> list[str]:
    return s.split()


def _argv(cmd: Command, out: Path, again: bool) -> list[str]:
    return cli([str(out) if a == "OUT" else a for a in cmd.args] + (cmd.resume if again else []))


def is_temporary(rel: Path) -> bool:
    return any(part.startswith(".") for part in rel.parts)


def files(root: Path) -> dict[Path, Path]:
    """Relative path -> path of every file under `root`, temporaries included."""
    return {p.relative_to(root): p for p in sorted(root.rglob("*")) if not p.is_dir()}


def _drop_timings(obj: object) -> object:
    if isinstance(obj, dict):
        return {k: _drop_timings(v) for k, v in obj.items() if k not in TIMING_KEYS}
    if isinstance(obj, list):
        return [_drop_timings(v) for v in obj]
    return obj


def normalised(path: Path) -> object:
    """What must match between runs: the bytes, less the timing fields of JSON and CSV files."""
    if path.name in TIMING_FILES:
        return sorted(json.loads(path.read_text()))  # the stages timed, not how long they took
    if path.suffix == ".json":
        return _drop_timings(json.loads(path.read_text()))
    if path.suffix == ".csv":
        rows = list(csv.DictReader(io.StringIO(path.read_text())))
        return [_drop_timings(r) for r in rows]
    return path.read_bytes()


def check_readable(path: Path) -> None:
    """Read `path` completely with the reader its kind has; raises if it is not whole."""
    from PIL import Image
    from safetensors.numpy import load_file

    from radar2lidar.preprocessing.store import load_prepared

    s = path.suffix
    if s == ".npz":
        with np.load(path, allow_pickle=False) as z:
            prepared = "radar_sc" in z.files and "config_hash" in z.files
            for k in z.files:
                z[k]
        if prepared:
            load_prepared(path)
    elif s == ".safetensors":
        load_file(str(path))
    elif s == ".json":
        json.loads(path.read_text())
    elif s == ".yaml":
        import yaml

        assert isinstance(yaml.safe_load(path.read_text()), dict), path
    elif s == ".csv":
        rows = list(csv.reader(io.StringIO(path.read_text())))
        assert rows and len({len(r) for r in rows}) == 1, path
    elif s == ".png":
        with Image.open(path) as im:
            im.load()
    elif s == ".bin":
        assert path.stat().st_size % 16 == 0, path  # Ouster: x, y, z, intensity float32
    elif s == ".txt":
        np.loadtxt(path)
    else:
        path.read_text()


@dataclass
class Tally:
    kills: int = 0  # mid-work: each left an output folder holding something to resume
    resumes: int = 0  # rounds whose resumed output equals the uninterrupted one
    rounds: int = 0
    finished_before_kill: int = 0
    early_kills: int = 0  # landed before any output existed: a plain rerun, retried
    files_checked: int = 0  # finished-named files read back after kills
    partial: list[str] = field(default_factory=list)  # finished-named files that did not read
    mismatches: list[str] = field(default_factory=list)
    leftovers: list[str] = field(default_factory=list)
    orphans: int = 0
    seconds: float = 0.0
    reference_seconds: float = 0.0
    output_after_seconds: float = 0.0  # when the uninterrupted run's output first held a file

    def summary(self, name: str) -> str:
        return (
            f"{name}: {self.kills} mid-work kills ({self.early_kills} more before any output, "
            f"retried), {self.resumes} identical resumes, "
            f"{len(self.partial)} partial files read ({self.files_checked} files checked after "
            f"kills), {len(self.leftovers)} temporaries left, {self.orphans} orphan workers, "
            f"{self.finished_before_kill} runs finished before their kill; "
            f"{self.seconds:.0f} s in all, an uninterrupted run {self.reference_seconds:.1f} s "
            f"(output from {self.output_after_seconds:.1f} s)"
        )


def _run(argv: list[str], timeout: float) -> None:
    r = subprocess.run(argv, capture_output=True, text=True, timeout=timeout, env=ENV)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed ({r.returncode}):\n{r.stderr[-3000:]}")


def _kill_at(argv: list[str], delay: float) -> tuple[bool, int]:
    """Start `argv`, SIGKILL its main process after `delay` s; (killed, orphans it left)."""
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True, env=ENV)  # fmt: skip
    try:
        proc.wait(delay)
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(argv)} failed:\n{proc.stderr.read()[-3000:]}")
        return False, 0
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    finally:
        proc.stderr.close()
    # Workers share the process group and must die with the main process. One still starting
    # up (importing) notices at its initializer, which may take a few seconds under load.
    for _ in range(200):
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            return True, 0
        time.sleep(0.05)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    return True, 1


def _same(a: Path, b: Path) -> bool:
    try:
        return normalised(a) == normalised(b)
    except (OSError, ValueError):
        return False


def check_after_kill(out: Path, ref: Path, cmd: Command, tally: Tally) -> None:
    for rel, path in files(out).items():
        if is_temporary(rel):
            continue
        tally.files_checked += 1
        if (ref / rel).is_file() and _same(path, ref / rel):
            continue
        try:
            check_readable(path)
        except Exception as e:  # noqa: BLE001 - any failure to read is a partial file read
            tally.partial.append(f"{cmd.name}: {rel}: {type(e).__name__}: {e}")
            continue
        if not any(fnmatch(str(rel), g) for g in cmd.evolving):
            tally.partial.append(f"{cmd.name}: {rel}: complete but not the finished file")


def compare(out: Path, ref: Path, cmd: Command, tally: Tally) -> bool:
    got, want = files(out), files(ref)
    left = [str(r) for r in got if is_temporary(r)]
    tally.leftovers += [f"{cmd.name}: {r}" for r in left]
    final = {r for r in got if not is_temporary(r)}
    expected = {r for r in want if not is_temporary(r)}
    bad = [f"{cmd.name}: missing {r}" for r in sorted(expected - final)]
    bad += [f"{cmd.name}: extra {r}" for r in sorted(final - expected)]
    both = sorted(final & expected)
    bad += [f"{cmd.name}: {r} differs" for r in both if not _same(got[r], want[r])]
    tally.mismatches += bad
    return not bad and not left


def has_output(out: Path) -> bool:
    """Whether `out` holds anything yet (a temporary or the lock counts): a kill before that
    lands in start-up, and its resume is a plain rerun."""
    return out.is_dir() and any(out.iterdir())


def reference(cmd: Command, work: Path, timeout: float = 300) -> tuple[Path, float, float]:
    """An uninterrupted run into `work/<name>/out`, moved to `work/<name>/ref`;
    (ref, seconds, seconds until its output first held something).

    Every round writes the same `out` path, so outputs that record their own path still match.
    """
    base = work / cmd.name
    ref, out = base / "ref", base / "out"
    shutil.rmtree(base, ignore_errors=True)
    argv = _argv(cmd, out, False)
    t0 = time.perf_counter()
    with tempfile.TemporaryFile("w+") as log:  # a file, not a pipe: it cannot fill and block
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=log, env=ENV, text=True)
        output_at = None
        while proc.poll() is None:  # poll, so kills can be drawn from the part that writes
            if output_at is None and has_output(out):
                output_at = time.perf_counter() - t0
            if time.perf_counter() - t0 > timeout:
                proc.kill()
            time.sleep(0.01)
        seconds = time.perf_counter() - t0
        log.seek(0)
        err = log.read()
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed ({proc.returncode}):\n{err[-3000:]}")
    out.rename(ref)
    return ref, seconds, seconds if output_at is None else output_at


def crash_rounds(
    cmd: Command,
    work: Path,
    rounds: int,
    seed: int,
    log: Callable[[str], None] = lambda s: None,
    max_kills: int = 1,
) -> Tally:
    """`rounds` times: kill `cmd` 1..max_kills times at seeded random moments, resume it to the
    end, and compare with the uninterrupted run.

    Kills are drawn uniformly between the moment the uninterrupted run's output appeared and
    its end. A run that beats its kill is redone with an earlier one; a kill that lands before
    any output exists (a slower start) is not counted and is redone with a later one."""
    tally = Tally()
    t_start = time.perf_counter()
    ref, duration, output_at = reference(cmd, work)
    tally.reference_seconds, tally.output_after_seconds = duration, output_at
    rng = np.random.default_rng([seed, sum(map(ord, cmd.name))])
    out = work / cmd.name / "out"
    for r in range(rounds):
        shutil.rmtree(out, ignore_errors=True)
        tally.rounds += 1
        killed, start, window = 0, output_at, duration
        planned = int(rng.integers(1, max_kills + 1))
        for _ in range(planned + 6):
            if killed == planned:
                break
            t0 = time.perf_counter()
            delay = start + float(rng.uniform(0.02, 0.98)) * max(window - start, 0.0)
            hit, orphans = _kill_at(_argv(cmd, out, killed > 0), delay)
            tally.orphans += orphans
            if not hit:
                tally.finished_before_kill += 1
                if killed:  # the resume finished: the round goes on to its check
                    break
                window = min(window, time.perf_counter() - t0)
                start = min(start, window / 2)
                shutil.rmtree(out)
                continue
            if not has_output(out):
                tally.early_kills += 1
                start = min(delay, window)  # output came later than this: kill later
                shutil.rmtree(out, ignore_errors=True)
                continue
            killed += 1
            tally.kills += 1
            check_after_kill(out, ref, cmd, tally)
        _run(_argv(cmd, out, killed > 0), 10 * duration + 60)
        if compare(out, ref, cmd, tally) and killed:
            tally.resumes += 1
        log(f"{cmd.name} round {r + 1}/{rounds} so far: {tally.kills} mid-work kills, "
            f"{tally.resumes} identical resumes, {len(tally.partial)} partial files read, "
            f"{len(tally.mismatches)} mismatches, {len(tally.leftovers)} temporaries left, "
            f"{tally.orphans} orphans")  # fmt: skip
    tally.seconds = time.perf_counter() - t_start
    return tally


@dataclass
class Race:
    rounds: int = 0
    both_finished: int = 0
    second_refused: int = 0  # stopped at once with "in use by PID"
    problems: list[str] = field(default_factory=list)

    def summary(self, name: str) -> str:
        return (
            f"{name}: {self.rounds} races of two runs into one output, {self.both_finished} with "
            f"both finishing, {self.second_refused} with one refused as in use, "
            f"{len(self.problems)} problems"
        )


def race_rounds(cmd: Command, work: Path, rounds: int, seed: int) -> Race:
    """`rounds` times: start the command twice into one output, the second after a seeded
    delay; each must finish, or stop with "in use by PID", and the output must equal the
    uninterrupted run's, with no temporary left."""
    race = Race()
    ref, duration, _ = reference(cmd, work)
    rng = np.random.default_rng([seed, 7, sum(map(ord, cmd.name))])
    out = work / cmd.name / "out"
    for _ in range(rounds):
        shutil.rmtree(out, ignore_errors=True)
        race.rounds += 1
        argv = _argv(cmd, out, False)
        popen = {"stdout": subprocess.DEVNULL, "stderr": subprocess.PIPE, "text": True, "env": ENV}
        first = subprocess.Popen(argv, **popen)
        time.sleep(float(rng.uniform(0, 0.5)) * duration)
        second = subprocess.Popen(argv, **popen)
        results = [(p.wait(10 * duration + 60), p.stderr.read()) for p in (first, second)]
        for p in (first, second):
            p.stderr.close()
        codes = [rc for rc, _ in results]
        refused = [rc == 2 and "in use by PID" in " ".join(err.split()) for rc, err in results]
        if codes == [0, 0]:
            race.both_finished += 1
        elif sorted(codes) == [0, 2] and any(refused):
            race.second_refused += 1
        else:
            odd = [err for rc, err in results if rc not in (0, 2)] or [results[1][1]]
            race.problems.append(f"{cmd.name}: exit codes {codes}: {odd[0][-800:]}")
        tally = Tally()
        if not compare(out, ref, cmd, tally):
            race.problems += tally.mismatches + tally.leftovers
    return race
