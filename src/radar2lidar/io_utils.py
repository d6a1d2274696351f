"""Atomic file output: a crash or Ctrl-C never leaves a half-written file that looks complete."""

from __future__ import annotations

import atexit
import contextlib
import csv
import functools
import glob
import inspect
import io
import json
import os
import shutil
import signal
import sys
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from radar2lidar.errors import OutputInUseError

T = TypeVar("T")

try:  # POSIX; elsewhere outputs are not locked
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None


def _process_umask() -> int:
    """The umask the process started with (reading it means setting it, so once, at import)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _process_umask()


def _lock_file(path: Path) -> int:
    """An open descriptor holding the flock of `path`, which is still that file's name."""
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip()
            os.close(fd)
            raise OutputInUseError(path.parent, holder) from None
        try:
            if os.stat(path).st_ino == os.fstat(fd).st_ino:
                return fd
        except FileNotFoundError:
            pass
        os.close(fd)  # the holder before us removed it as we opened it: take the new one


@contextlib.contextmanager
def output_lock(output: str | Path) -> Iterator[None]:
    """Hold the output folder `output` for this process while the block runs.

    A second process asking for the same folder gets OutputInUseError at once, naming the PID
    that holds it, instead of interleaving its writes with the first one's. The lock is an
    flock on `output/.lock` (the folder is created), removed on release. The kernel drops
    the flock when its holder exits, even by SIGKILL, so a crashed run leaves at most an
    unlocked `.lock`, which the next run takes over.
    """
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    if fcntl is None:  # pragma: no cover
        yield
        return
    path = output / ".lock"
    fd = _lock_file(path)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        path.unlink(missing_ok=True)  # while still held: a waiting opener then retries
        os.close(fd)


def locks_output(fn: Callable[..., T]) -> Callable[..., T]:
    """Run `fn` holding `output_lock` on its `out` folder: one writer per output at a time."""
    signature = inspect.signature(fn)

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> T:
        with output_lock(signature.bind(*args, **kwargs).arguments["out"]):
            return fn(*args, **kwargs)

    return wrapper


def _held(path: Path) -> int | None:
    """A descriptor holding `path`'s flock, or None when a live writer holds it (or it is gone)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def _sweep_stale(final: Path, suffix: str) -> None:
    """Remove the temporaries of `final` left by writers that died (SIGKILL, power loss).

    A live writer holds an flock on its temporary until the rename, and the kernel drops it when
    the writer dies, so a temporary whose flock can be taken is abandoned: the next write of the
    same output cleans up after a crash instead of leaving hidden files to pile up.
    """
    for path in final.parent.glob(f".{glob.escape(final.name)}.*{suffix}"):
        fd = _held(path)
        if fd is not None:
            try:
                _remove(path)
            finally:
                os.close(fd)


@contextlib.contextmanager
def _temporary(final: Path, suffix: str, make: Callable[[], str]) -> Iterator[Path]:
    """A new temporary beside `final` from `make`, flocked while the block runs (so no sweep
    takes it), after sweeping away the temporaries of dead writers; removed unless renamed."""
    final.parent.mkdir(parents=True, exist_ok=True)
    if fcntl is None:  # pragma: no cover
        fd, tmp = None, Path(make())
    else:
        _sweep_stale(final, suffix)
        while True:
            tmp = Path(make())
            try:  # another writer's sweep may take and remove it before we hold it
                fd = os.open(tmp, os.O_RDONLY)
            except FileNotFoundError:
                continue
            fcntl.flock(fd, fcntl.LOCK_EX)  # waits only while a sweep of another run removes it
            with contextlib.suppress(FileNotFoundError):
                if os.stat(tmp).st_ino == os.fstat(fd).st_ino:
                    break
            os.close(fd)
    try:
        yield tmp
    except OSError as e:
        if e.filename is None:  # a failed write() names no file: name the output, not `tmp`
            e.filename = str(final)
        raise
    finally:
        if tmp.exists() or tmp.is_symlink():
            _remove(tmp)
        if fd is not None:
            os.close(fd)


def _mkstemp(final: Path) -> str:
    fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent)
    os.close(fd)
    return tmp


@contextlib.contextmanager
def atomic_path(final: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `final`; rename it onto `final` only if the block succeeds.

    The result gets the permissions an ordinary open() would give it (0666 less the umask),
    not mkstemp's private 0600, so collaborators on shared storage can read it. Temporaries
    that killed writers left beside `final` are removed first.
    """
    final = Path(final)
    with _temporary(final, ".tmp", lambda: _mkstemp(final)) as tmp:
        yield tmp
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, final)


def _mkdtemp(final: Path) -> str:
    return tempfile.mkdtemp(prefix=f".{final.name}.", suffix=".partial", dir=final.parent)


@contextlib.contextmanager
def atomic_directory(final: str | Path) -> Iterator[Path]:
    """Yield a temporary directory beside `final`; it replaces `final` if the block succeeds.

    Like `atomic_path`, the directory gets the umask's permissions, not mkdtemp's 0700. An old
    `final` is renamed away before it is deleted, so a crash never leaves it half deleted under
    its own name (where its surviving files would look like a finished result).
    """
    final = Path(final)
    with _temporary(final, ".partial", lambda: _mkdtemp(final)) as tmp:
        yield tmp
        os.chmod(tmp, 0o777 & ~_UMASK)
        if final.exists():
            old = Path(_mkdtemp(final))  # unlocked: a sweep removes it if we die now
            os.replace(final, old)
            os.replace(tmp, final)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, final)


def _end_at_once() -> None:
    """A pool worker's last exit handler: its results are sent and its files closed, and tearing
    down an interpreter that loaded numba takes a third of a second, which the pool's shutdown
    would wait for."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(0)


def pool_worker_setup(parent: int) -> None:
    """Process-pool initializer: the worker is killed when the process that started it dies,
    and it ends without tearing its interpreter down (`_end_at_once`, which runs after the exit
    handlers of everything the worker imports later).

    Otherwise the workers of a SIGKILLed run go on writing into an output whose lock died with
    their parent, racing the run that resumes it (Linux; elsewhere a no-op past the check).
    """
    with contextlib.suppress(OSError, AttributeError):
        import ctypes

        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the parent died before the prctl
        os._exit(1)
    atexit.register(_end_at_once)


def spawn_pool(workers: int):
    """A process pool of `workers` spawned workers (fork is unsafe once torch, numba or BLAS
    threads exist) that die with a SIGKILLed parent and end at once when the pool shuts down."""
    import concurrent.futures as cf
    import multiprocessing as mp

    return cf.ProcessPoolExecutor(
        max_workers=workers,
        mp_context=mp.get_context("spawn"),
        initializer=pool_worker_setup,
        initargs=(os.getpid(),),
    )


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(path: str | Path, text: str) -> None:
    write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: str | Path, obj: Any) -> None:
    write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=True, default=json_default) + "\n")


def savez_atomic(path: str | Path, compressed: bool = False, **arrays: np.ndarray) -> None:
    """np.savez to a temporary file, then rename; `path` should end in .npz."""
    save = np.savez_compressed if compressed else np.savez
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        save(f, **arrays)


def json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_csv_atomic(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Rows of dicts as CSV with the first row's keys as the header, written atomically."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]) if rows else ["empty"])
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(path, buf.getvalue())
