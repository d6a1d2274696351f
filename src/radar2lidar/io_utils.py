"""Atomic file output: a crash or Ctrl-C never leaves a half-written file that looks complete."""

from __future__ import annotations

import contextlib
import csv
import functools
import inspect
import io
import json
import os
import shutil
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


@contextlib.contextmanager
def atomic_path(final: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `final`; rename it onto `final` only if the block succeeds.

    The result gets the permissions an ordinary open() would give it (0666 less the umask),
    not mkstemp's private 0600, so collaborators on shared storage can read it.
    """
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o666 & ~_UMASK)
        os.replace(tmp_path, final)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


@contextlib.contextmanager
def atomic_directory(final: str | Path) -> Iterator[Path]:
    """Yield a temporary directory beside `final`; it replaces `final` if the block succeeds.

    Like `atomic_path`, the directory gets the umask's permissions, not mkdtemp's 0700.
    """
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=".partial", dir=final.parent))
    try:
        yield tmp
        os.chmod(tmp, 0o777 & ~_UMASK)
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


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
