"""Atomic outputs: all or nothing, and the permissions an ordinary open() would give."""

from __future__ import annotations

import stat

import pytest

from radar2lidar import io_utils
from radar2lidar.io_utils import atomic_directory, write_text_atomic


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
