"""Atomic outputs: all or nothing, and the permissions an ordinary open() would give."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from radar2lidar import io_utils
from radar2lidar.errors import OutputInUseError
from radar2lidar.io_utils import atomic_directory, locks_output, output_lock, write_text_atomic


def _mode(path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.mark.parametrize(("umask", "file_mode", "dir_mode"), [(0o022, 0o644, 0o755),
                                                               (0o077, 0o600, 0o700),
                                                               (0o002, 0o664, 0o775)])  # fmt: skip
def test_outputs_respect_the_umask(tmp_path, monkeypatch, umask, file_mode, dir_mode):
    monkeypatch.setattr(io_utils, "_UMASK", umask)
    write_text_atomic(tmp_path / "a.txt", "x")
    assert _mode(tmp_path / "a.txt") == file_mode
    with atomic_directory(tmp_path / "d") as tmp:
        (tmp / "inner.txt").write_text("y")
    assert _mode(tmp_path / "d") == dir_mode


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "a.txt"
    write_text_atomic(target, "old")
    with pytest.raises(RuntimeError), io_utils.atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("crash")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


HOLD = """
import sys, time
from radar2lidar.io_utils import output_lock
with output_lock(sys.argv[1]):
    print("held", flush=True)
    time.sleep(60)
"""


def _holder(path):
    """A second process holding `path`'s lock, started and holding when this returns."""
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(path)], stdout=subprocess.PIPE,
                            text=True)  # fmt: skip
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_second_writer_stops_at_once_naming_the_first(tmp_path):
    calls = []

    @locks_output
    def write(db: str, out, extra: int = 0) -> str:
        calls.append(out)
        return "done"

    holder = _holder(tmp_path / "res")
    try:
        for call in (
            lambda: write("x", tmp_path / "res"),
            lambda: write("x", out=tmp_path / "res"),
        ):
            with pytest.raises(OutputInUseError, match=f"in use by PID {holder.pid}"):
                call()
        assert calls == [] and write("x", tmp_path / "other") == "done"  # other outputs are free
    finally:
        holder.kill()  # SIGKILL: the kernel drops its lock, nothing stale is left
        holder.wait()
    assert (tmp_path / "res" / ".lock").exists()  # the killed holder's, unlocked: taken over
    assert write("x", tmp_path / "res") == "done"
    assert not (tmp_path / "res" / ".lock").exists()


def test_the_other_order_and_the_cli_message(tmp_path):
    from training_util import write_prepared_sessions
    from typer.testing import CliRunner

    from radar2lidar.cli.main import app

    out = tmp_path / "res"
    with output_lock(out):  # this process first: another one is refused
        r = subprocess.run([sys.executable, "-c", HOLD, str(out)], capture_output=True, text=True)
        assert r.returncode != 0 and f"in use by PID {os.getpid()}" in r.stderr
    assert not (out / ".lock").exists()  # released: nothing left behind
    db, q = write_prepared_sessions(tmp_path / "data", frames_per_session=20)[:2]
    holder = _holder(out)
    try:
        args = ["evaluate", "--database", str(db), "--query", str(q), "--out", str(out),
                "--no-progress", "--no-figures", "--checkpoint", str(tmp_path)]  # fmt: skip
        r = CliRunner().invoke(app, args)
        assert r.exit_code == 2 and f"in use by PID {holder.pid}" in " ".join(r.output.split())
        assert not (out / "metrics.json").exists()
    finally:
        holder.kill()
        holder.wait()


def test_temporaries_of_dead_writers_are_swept_and_live_ones_kept(tmp_path):
    """A killed writer leaves `.name.*.tmp` behind, unlocked: the next write of `name` removes
    it. A live writer's temporary is flocked, and stays."""
    import fcntl

    dead = tmp_path / ".a.txt.dead.tmp"
    dead.write_text("half")
    (tmp_path / ".b.dead.partial").mkdir()
    live = tmp_path / ".a.txt.live.tmp"
    live.write_text("being written")
    fd = os.open(live, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)  # another open file description: held as a live writer's
    try:
        write_text_atomic(tmp_path / "a.txt", "done")
        with atomic_directory(tmp_path / "a.txt.d"):
            pass
    finally:
        os.close(fd)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == [".a.txt.live.tmp", ".b.dead.partial", "a.txt", "a.txt.d"]
    with atomic_directory(tmp_path / "b"):  # a folder's write sweeps its `.partial` twins
        pass
    assert not (tmp_path / ".b.dead.partial").exists() and (tmp_path / "b").is_dir()


def test_a_temporary_swept_before_its_writer_holds_it_is_made_again(tmp_path, monkeypatch):
    """Between creating its temporary and taking the flock, a writer's file is unlocked, and a
    concurrent writer of the same output (two `prepare` runs) may sweep it away: the writer
    then makes another instead of failing on the missing file."""
    made = []
    real_mkstemp = io_utils._mkstemp

    def mkstemp_then_swept(final):
        name = real_mkstemp(final)
        made.append(name)
        if len(made) == 1:
            os.unlink(name)  # the other run's sweep, in the window
        return name

    monkeypatch.setattr(io_utils, "_mkstemp", mkstemp_then_swept)
    write_text_atomic(tmp_path / "a.txt", "done")
    assert len(made) == 2 and (tmp_path / "a.txt").read_text() == "done"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


def test_a_replaced_folder_is_never_half_deleted_under_its_name(tmp_path, monkeypatch):
    final = tmp_path / "session"
    with atomic_directory(final) as tmp:
        (tmp / "session.json").write_text("{}")
        (tmp / "data.bin").write_bytes(b"x")
    seen = []
    real_rmtree = io_utils.shutil.rmtree

    def rmtree(path, *a, **k):
        seen.append(Path(path).name)
        assert not final.exists() or (final / "new.txt").exists()  # never the old one, partly
        real_rmtree(path, *a, **k)

    monkeypatch.setattr(io_utils.shutil, "rmtree", rmtree)
    with atomic_directory(final) as tmp:
        (tmp / "new.txt").write_text("new")
    assert sorted(p.name for p in final.iterdir()) == ["new.txt"]
    assert seen and all(name.startswith(".session.") for name in seen)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["session"]


def _register_exit_marker(path: str) -> int:
    import atexit

    atexit.register(Path(path).write_text, "ran")
    return os.getpid()


def test_pool_workers_end_at_once_after_their_own_exit_handlers(tmp_path):
    """Workers skip their interpreter's teardown, but what their tasks registered still runs."""
    markers = [tmp_path / f"{k}.txt" for k in range(2)]
    with io_utils.spawn_pool(2) as pool:
        pids = list(pool.map(_register_exit_marker, map(str, markers)))
    assert all(pid != os.getpid() for pid in pids)
    assert [m.read_text() for m in markers] == ["ran", "ran"]
