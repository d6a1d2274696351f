"""`prepare --ray` and `simulate --ray`: the same bytes as the serial run, resume from the same
chunk files, clear errors, and a one-line install hint when Ray is missing."""

from __future__ import annotations

import filecmp
import json
import logging
import os
import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from preprocessing_util import open_synthetic, write_synthetic
from typer.testing import CliRunner

from radar2lidar.cli.main import app
from radar2lidar.config import RepresentationConfig, load_config
from radar2lidar.errors import DatasetError
from radar2lidar.preprocessing import prepare as prep
from radar2lidar.simulation.api import simulate

ray = pytest.importorskip("ray")
from radar2lidar.cluster import ray_session  # noqa: E402
from radar2lidar.preprocessing.prepare_ray import prepare_on_ray  # noqa: E402

CFG = RepresentationConfig(submap_max_distance=25.0)
TESTS = str(Path(__file__).resolve().parent)


@pytest.fixture(scope="module")
def local_ray():
    """One small local instance for the module (2 CPUs, no dashboard), through the same
    `ray_session` the commands use; its workers import `preprocessing_util` from tests/."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PYTHONPATH", os.pathsep.join([TESTS, os.environ.get("PYTHONPATH", "")]))
        with ray_session(cpus=2) as session:
            assert session.cluster_resources()["CPU"] == 2
            yield session
    assert not ray.is_initialized()


def serial(src: Path, out: Path) -> Path:
    return prep.prepare_sequence(
        src, out, CFG, opener=open_synthetic, progress=False, log=lambda _m: None, chunk_frames=8
    )


def on_ray(srcs: list[Path], out: Path, log=lambda _m: None) -> list[Path]:
    return prepare_on_ray(
        srcs, out, CFG, opener=open_synthetic, progress=False, log=log, chunk_frames=8
    )


def same_files(a: Path, b: Path) -> None:
    """Every file of folder `a` is in `b` byte for byte, and no other file."""
    cmp = filecmp.dircmp(a, b)
    assert not (cmp.left_only or cmp.right_only or cmp.diff_files or cmp.funny_files), cmp.report()
    _, mismatch, errors = filecmp.cmpfiles(a, b, cmp.common_files, shallow=False)
    assert not mismatch and not errors
    for sub in cmp.common_dirs:
        same_files(a / sub, b / sub)


def test_ray_prepare_is_byte_identical_to_serial(local_ray, tmp_path):
    srcs = [
        write_synthetic(tmp_path / n, frames=f, seed=s) for n, f, s in [("a", 24, 0), ("b", 20, 1)]
    ]
    for src in srcs:
        serial(src, tmp_path / "serial")
    paths = on_ray(srcs, tmp_path / "ray")
    assert paths == [tmp_path / "ray" / "a.npz", tmp_path / "ray" / "b.npz"]
    same_files(tmp_path / "serial", tmp_path / "ray")  # .npz, .yaml, and no chunks left
    assert np.load(paths[0])["lidar_sc"].any()


def test_ray_prepare_resumes_from_the_serial_chunk_files(local_ray, tmp_path):
    src = write_synthetic(tmp_path / "d", frames=24)
    out = tmp_path / "out"
    job = prep.plan_sequence(
        src, out, CFG, open_synthetic, skip_bad_frames=False, say=lambda _m: None, chunk_frames=8
    )
    assert isinstance(job, prep.SequenceJob) and len(job.todo) == 3
    # A finished chunk left by an interrupted run, marked so reuse shows in the result.
    data = prep.compute_chunk(job.seq, job.plan, CFG, 8, 16, False)
    data["radar_sc"][:] = 7
    np.savez(job.chunk_path(8, 16), **data)
    msgs: list[str] = []
    (path,) = on_ray([src], out, log=msgs.append)
    assert "resuming d: reusing 1 of 3 finished chunks" in msgs
    radar = np.load(path)["radar_sc"]
    assert (radar[8:16] == 7).all() and not (radar[:8] == 7).all()
    msgs.clear()
    assert on_ray([src], out, log=msgs.append) == [path]
    assert any("up to date" in m for m in msgs)


def test_ray_prepare_bad_frames_fail_clearly(local_ray, tmp_path):
    src = write_synthetic(tmp_path / "d", frames=12, bad_radar_frames=[9])
    with pytest.raises(DatasetError, match="truncated image"):
        on_ray([src], tmp_path / "out")
    assert not (tmp_path / "out" / "d.npz").exists()


def test_ray_simulate_is_byte_identical_to_serial(local_ray, tmp_path, capsys):
    sets = [
        "simulation.sessions=2",
        "simulation.route_length=100",
        "simulation.max_frames=2",
        "simulation.lidar_columns=900",
    ]
    cfg = load_config("cpu", overrides=sets).simulation
    simulate(cfg, tmp_path / "serial", progress=False, workers=1)
    paths = simulate(cfg, tmp_path / "ray", progress=True, ray=(None, None))
    assert [p.name for p in paths] == ["session_00", "session_01"]
    same_files(tmp_path / "serial", tmp_path / "ray")
    # Each session's bar, counted in its task, is drawn by the driver and ends complete.
    frames = [json.loads((p / "session.json").read_text()) for p in paths]
    err = capsys.readouterr().err
    for p, f in zip(paths, frames, strict=True):
        total = f["radar_frames"] + f["lidar_frames"]
        assert re.search(rf"{p.name}: 100%.* {total}/{total} ", err), err


@pytest.mark.parametrize("command", [["prepare", "seq", "--out", "p"], ["simulate", "--out", "s"]])
def test_without_ray_the_flag_says_how_to_install_it(command, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    monkeypatch.chdir(tmp_path)
    (tmp_path / "seq").mkdir()
    res = CliRunner().invoke(app, [*command, "--ray"])
    assert res.exit_code == 2, res.output
    line = " ".join(res.output.split())
    assert "--ray needs Ray, which is not installed: pip install 'radar2lidar[cluster]'" in line
    assert not (tmp_path / "p").exists() and not (tmp_path / "s").exists()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--ray-address", "data/KAIST01"], "not a Ray address"),
        (["--ray-address", "auto", "--workers", "2"], "--workers sizes a local Ray instance"),
    ],
)
def test_ray_options_are_checked_before_any_work(extra, message, tmp_path):
    (tmp_path / "seq").mkdir()
    res = CliRunner().invoke(
        app, ["prepare", str(tmp_path / "seq"), "--out", str(tmp_path / "p"), *extra]
    )
    assert res.exit_code == 2 and message in " ".join(res.output.split()), res.output
    assert not (tmp_path / "p").exists()


def test_the_commands_import_without_ray():
    """The CLI and both Ray paths import with Ray absent: it is needed only once asked for."""
    code = (
        "import sys; sys.modules['ray'] = None\n"
        "import radar2lidar.cli.main, radar2lidar.preprocessing.prepare_ray, "
        "radar2lidar.simulation.api\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def test_a_local_instance_is_new_even_where_a_cluster_runs(monkeypatch):
    """ray.init(address=None) would join a cluster found on the machine (and then refuse
    num_cpus): without an address the session asks for a new local instance."""
    calls: list = []
    fake = SimpleNamespace(
        is_initialized=lambda: False,
        init=lambda **kw: calls.append(kw),
        shutdown=lambda: calls.append("shutdown"),
    )
    monkeypatch.setitem(sys.modules, "ray", fake)
    with ray_session(cpus=3):
        pass
    with ray_session("10.0.0.5:6379"):
        pass
    quiet = {"include_dashboard": False, "logging_level": logging.WARNING}
    assert calls == [
        {**quiet, "address": "local", "num_cpus": 3},
        "shutdown",
        {**quiet, "address": "10.0.0.5:6379"},
        "shutdown",
    ]
