"""A full disk ends in one clear line and no partial output; read-only inputs stay untouched.

The disk "fills" after a set number of file writes: the next write puts half its bytes down and
raises ENOSPC, as a real full disk does. The write routes outputs take are covered (Path.
write_bytes, np.savez[_compressed], np.savetxt, PIL's Image.save); every output, the simulator's
point files included, takes one of them.
"""

from __future__ import annotations

import errno
import hashlib
import io
import os
import pathlib
import shutil
import stat
from collections.abc import Callable
from pathlib import Path

import numpy as np
import PIL.Image
import pytest
from crash_util import check_readable, files, is_temporary, normalised
from typer.testing import CliRunner

from radar2lidar.cli.main import app

runner = CliRunner()


class FullDisk:
    """Lets `budget` file writes through; each later one writes half its bytes, then ENOSPC."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, budget: int):
        self.budget = budget
        self.failures: list[str] = []  # names of the files whose write failed, in order
        self.write_bytes = write_bytes = pathlib.Path.write_bytes
        monkeypatch.setattr(
            pathlib.Path, "write_bytes", lambda p, data: self._write(p, write_bytes, p, data)
        )
        for name in ("savez", "savez_compressed", "savetxt"):
            fn = getattr(np, name)
            monkeypatch.setattr(
                np, name, lambda f, *a, _fn=fn, **k: self._write(f, _fn, f, *a, **k)
            )
        save = PIL.Image.Image.save

        def image_save(im, fp, format=None, **params):
            format = format or PIL.Image.registered_extensions().get(Path(str(fp)).suffix.lower())
            return self._write(fp, lambda f: save(im, f, format, **params), fp)

        monkeypatch.setattr(PIL.Image.Image, "save", image_save)

    def _write(self, target, fn: Callable, *args, **kwargs):
        if isinstance(target, io.BytesIO) or self.budget > 0:  # memory, or room left
            self.budget -= not isinstance(target, io.BytesIO)
            return fn(*args, **kwargs)
        self.failures.append(Path(str(getattr(target, "name", target))).name)
        if fn is self.write_bytes:
            data = bytes(args[1])
        else:
            buf = io.BytesIO()
            fn(buf, *args[1:], **kwargs)
            data = buf.getvalue()
        half = data[: len(data) // 2]
        if isinstance(target, (str, Path)):
            with open(target, "wb") as f:
                f.write(half)
        else:
            target.write(half)
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _run(args: list[str]) -> str:
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    return r.output


def _reference(args: list[str], out: Path, monkeypatch) -> tuple[Path, int]:
    """An uninterrupted run into `out`, moved beside it (outputs may record their own path),
    and the number of file writes it made."""
    with monkeypatch.context() as m:
        disk = FullDisk(m, 10**9)
        _run(args)
    ref = out.with_name(out.name + "_ref")
    out.rename(ref)
    return ref, 10**9 - disk.budget


def _full_disk_then_room(args, out, monkeypatch, budget, again=()) -> FullDisk:
    """A run on a disk that fills after `budget` writes (-k: all but the last k)."""
    ref, writes = _reference(args, out, monkeypatch)
    budget = writes + budget if budget < 0 else budget
    with monkeypatch.context() as m:
        disk = FullDisk(m, budget)
        r = runner.invoke(app, args)
    assert disk.failures, f"the disk never filled with budget {budget}: nothing was tested"
    text = " ".join(r.output.split())
    assert r.exit_code == 2 and "No space left on device" in text, r.output
    assert "Traceback" not in r.output and "nothing half-written was kept" in text
    if out.exists():
        for rel, path in files(out).items():  # what is left under a final name is whole
            if is_temporary(rel):
                assert ".chunks" in str(rel), f"temporary {rel} left behind"  # resumable work
            else:
                check_readable(path)
                assert normalised(path) == normalised(ref / rel) or rel.suffix in (".csv",)
    _run([*args, *again])  # room again: the next run finishes, trusting nothing partial
    got, want = files(out), files(ref)
    assert {r for r in got if not is_temporary(r)} == {r for r in want if not is_temporary(r)}
    assert not [r for r in got if is_temporary(r)]
    for rel, path in want.items():
        assert normalised(got[rel]) == normalised(path), rel
    return disk


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    """A MulRan drive, two prepared sessions, a trained run, a map with a route."""
    from preprocessing_util import write_mulran_scene
    from training_util import tiny_config, write_prepared_sessions

    from radar2lidar.training.trainer import train

    root = tmp_path_factory.mktemp("inputs")
    write_mulran_scene(root / "drive", frames=10)
    db, q = write_prepared_sessions(root / "prepared", frames_per_session=40)
    train(tiny_config("joint", "training.epochs=1"), [db, q], root / "run", progress=False)
    img = np.zeros((200, 200), np.uint8)
    img[[20, 180], 20:180] = 255
    img[20:180, [20, 180]] = 255
    (root / "map").mkdir()
    PIL.Image.fromarray(img, mode="L").save(root / "map" / "map.png")
    (root / "map" / "map.yaml").write_text(
        "image: map.png\nresolution: 0.5\npixel_from_world: [[2.0, 0.0, 100.0], "
        "[0.0, -2.0, 100.0]]\n"
    )
    x = np.linspace(-20, 20, 12)
    np.savetxt(root / "map" / "poses_a.txt", np.column_stack([x, np.zeros(12), np.zeros(12)]))
    return {"root": root, "drive": root / "drive", "db": db, "q": q, "run": root / "run",
            "map": root / "map"}  # fmt: skip


@pytest.mark.parametrize("budget", [0, 1, -1])
def test_prepare_on_a_full_disk(inputs, tmp_path, monkeypatch, budget):
    """budget 0: a chunk fails; 1: the prepared .npz; -1: its .yaml."""
    out = tmp_path / "out"
    args = ["prepare", str(inputs["drive"]), "--out", str(out), "--no-progress"]
    _full_disk_then_room(args, out, monkeypatch, budget)


@pytest.mark.parametrize(
    ("budget", "fails"), [(0, "config.yaml"), (3, ".png"), (5, ".bin"), (-1, "world.json")]
)
def test_simulate_on_a_full_disk(tmp_path, monkeypatch, budget, fails):
    """The failing write: config.yaml, a radar scan or a lidar point file inside the session,
    world.json."""
    out = tmp_path / "out"
    args = ["simulate", "--preset", "cpu", "--sessions", "1", "--max-frames", "4", "--set",
            "simulation.route_length=200", "--set", "simulation.lidar_columns=180",
            "--no-progress", "--out", str(out)]  # fmt: skip
    disk = _full_disk_then_room(args, out, monkeypatch, budget)
    assert fails in disk.failures[0], f"the full disk hit {disk.failures[0]}, not a {fails}"


@pytest.mark.parametrize("budget", [2, 4, -3, -2, -1])
def test_a_checkpoint_save_on_a_full_disk(inputs, tmp_path, monkeypatch, budget):
    """2: the first model.safetensors fails; 4: its state.json; -3: metrics.csv after the last
    checkpoint; -2: metrics.csv rewritten at the end; -1: loss_curve.png."""
    out = tmp_path / "out"
    args = ["train", "--preset", "cpu", "--out", str(out), "--train", str(inputs["db"]),
            "--train", str(inputs["q"]), "--no-progress", "--set", "model.base_channels=4",
            "--set", "training.batch_size=4", "--set", "training.triplets_per_epoch=8",
            "--set", "training.epochs=2", "--set", "training.num_threads=1"]  # fmt: skip
    _full_disk_then_room(args, out, monkeypatch, budget, again=["--resume"])


def _digests(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else ""
        for p in sorted(root.rglob("*"))
    }


def _chmod_tree(root: Path, writable: bool) -> None:
    w = stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH
    for p in [root, *root.rglob("*")]:
        mode = p.stat().st_mode
        p.chmod(mode | stat.S_IWUSR if writable else mode & ~w)


def test_read_only_inputs_stay_untouched(inputs, tmp_path):
    """Every command that reads files runs on a read-only copy of them; the copy is byte for
    byte the same afterwards, and holds no new file. (As root the permissions stop nothing, so
    there only the checksums can tell.)"""
    ro = tmp_path / "ro"
    shutil.copytree(inputs["root"], ro)
    _chmod_tree(ro, writable=False)
    before = _digests(ro)
    out = tmp_path / "out"
    db, q = (str(ro / "prepared" / inputs[k].name) for k in ("db", "q"))
    run = str(ro / "run")
    try:
        _run(["prepare", str(ro / "drive"), "--out", str(out / "prep"), "--no-progress"])
        small = ["model.base_channels=4", "training.epochs=1", "training.triplets_per_epoch=8",
                 "training.batch_size=4"]  # fmt: skip
        _run(["train", "--preset", "cpu", "--out", str(out / "run"), "--train", db, "--train", q,
              "--no-progress", *(a for s in small for a in ("--set", s))])  # fmt: skip
        _run(["evaluate", "--database", db, "--query", q, "--checkpoint", run,
              "--out", str(out / "eval"), "--no-progress", "--no-figures"])  # fmt: skip
        _run(["embed", "--checkpoint", run, "--prepared", db, "--out", str(out / "s.npz")])
        _run(["simulate", "--preset", "cpu", "--map", str(ro / "map" / "map.yaml"), "--poses",
              str(ro / "map" / "poses_a.txt"), "--set", "simulation.lidar_columns=180",
              "--no-progress", "--out", str(out / "sim")])  # fmt: skip
        _run(["info", str(ro / "drive")])
        after = _digests(ro)
    finally:
        _chmod_tree(ro, writable=True)
    assert after == before
