"""The prepare pipeline: store contents, no-op re-runs, stale configs, resume, workers, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from preprocessing_util import open_synthetic, write_synthetic
from typer.testing import CliRunner

import radar2lidar.preprocessing.prepare as prep
from radar2lidar.cli.main import app
from radar2lidar.config import RepresentationConfig
from radar2lidar.errors import DatasetError
from radar2lidar.preprocessing.store import load_prepared

CFG = RepresentationConfig(submap_max_distance=25.0)


def run(src: Path, out: Path, cfg=CFG, **kw) -> tuple[Path, list[str]]:
    messages: list[str] = []
    kw.setdefault("chunk_frames", 8)
    path = prep.prepare_sequence(
        src, out, cfg, opener=open_synthetic, progress=False, log=messages.append, **kw
    )
    return path, messages


def test_prepare_writes_the_store_and_agrees_across_sensors(tmp_path):
    src = write_synthetic(tmp_path / "drive_a", frames=20)
    path, msgs = run(src, tmp_path / "out")
    assert path == tmp_path / "out" / "drive_a.npz"
    p = load_prepared(path)
    assert len(p) == 20 and p.name == "drive_a"
    assert p.radar_sc.dtype == np.uint8 and p.radar_sc.shape == (20, 40, 120)
    assert p.lidar_sc.dtype == np.uint8 and set(np.unique(p.lidar_sc)) <= {0, 1}
    assert p.config == CFG and p.source == str(src.resolve())
    np.testing.assert_array_equal(p.timestamps, open_synthetic(src).timestamps)
    assert (tmp_path / "out" / "drive_a.yaml").read_text().startswith("representation:")
    assert not (tmp_path / "out" / ".drive_a.chunks").exists()
    # The synthetic radar and lidar see the same walls: bright radar cells are mostly occupied
    # lidar cells, and far fewer once the sectors are misaligned by 30 degrees.
    radar, lidar = p.radar_sc > 120, p.lidar_sc > 0
    hit = (radar & lidar).sum() / radar.sum()
    rolled = (np.roll(radar, 10, axis=2) & lidar).sum() / radar.sum()
    assert hit > 0.6 and rolled < hit / 3


def test_rerun_is_a_noop_and_a_new_config_recomputes(tmp_path):
    src = write_synthetic(tmp_path / "d", frames=10)
    path, _ = run(src, tmp_path / "out")
    mtime = path.stat().st_mtime_ns
    _, msgs = run(src, tmp_path / "out")
    assert any("up to date" in m for m in msgs) and path.stat().st_mtime_ns == mtime
    cfg2 = CFG.model_copy(update={"lidar_min_points": 1})
    _, msgs = run(src, tmp_path / "out", cfg=cfg2)
    assert any("different config" in m and "recomputing" in m for m in msgs)
    p = load_prepared(path)
    assert p.config == cfg2
    assert p.lidar_sc.sum() > load_prepared(run(src, tmp_path / "o2")[0]).lidar_sc.sum()


def test_resume_reuses_finished_chunks_and_discards_stale_ones(tmp_path, monkeypatch):
    src = write_synthetic(tmp_path / "d", frames=30)
    reference = load_prepared(run(src, tmp_path / "ref")[0])
    real = prep.compute_chunk
    calls: list[int] = []

    def flaky(*args, **kwargs):
        calls.append(args[3])
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(prep, "compute_chunk", flaky)
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        run(src, out)
    chunk_dirs = list((out / ".d.chunks").iterdir())
    assert len(chunk_dirs) == 1 and len(list(chunk_dirs[0].glob("*.npz"))) == 2
    calls.clear()
    monkeypatch.setattr(prep, "compute_chunk", real)
    monkeypatch.setattr(prep, "compute_chunk", lambda *a, **k: calls.append(a[3]) or real(*a, **k))
    path, msgs = run(src, out)
    assert any("reusing 2 of 4 finished chunks" in m for m in msgs)
    assert calls == [16, 24]
    p = load_prepared(path)
    np.testing.assert_array_equal(p.radar_sc, reference.radar_sc)
    np.testing.assert_array_equal(p.lidar_sc, reference.lidar_sc)
    # Chunks left by another config are never reused.
    stale = out / ".d.chunks" / "0123456789abcdef-x-c8"
    stale.mkdir(parents=True)
    path.unlink()
    _, msgs = run(src, out)
    assert any("discarding chunks" in m for m in msgs) and not stale.exists()


def test_a_run_finished_by_another_run_meanwhile_returns_its_file(tmp_path, monkeypatch):
    """Two runs into one folder: the other run writes the file and removes the chunks while
    this one computes its last chunk. This run then returns that file, with no chunks left."""
    src = write_synthetic(tmp_path / "d", frames=24)
    reference = load_prepared(run(src, tmp_path / "ref")[0])
    out, real = tmp_path / "out", prep.compute_chunk

    def other_run_finishes_first(*args, **kwargs):
        if args[3] == 16:  # this run's last chunk
            monkeypatch.setattr(prep, "compute_chunk", real)
            run(src, out)
        return real(*args, **kwargs)

    monkeypatch.setattr(prep, "compute_chunk", other_run_finishes_first)
    path, msgs = run(src, out)
    assert any("up to date" in m for m in msgs)
    np.testing.assert_array_equal(load_prepared(path).radar_sc, reference.radar_sc)
    assert not (out / ".d.chunks").exists()


def test_a_chunk_whose_folder_another_run_removed_mid_write_returns_its_file(tmp_path, monkeypatch):
    """The narrower race: the other run finishes the file and removes the chunk folder after
    this run wrote its last chunk's temporary file and before it renamed it, so the rename
    fails (FileNotFoundError). This run then returns the other run's file, with no chunks left;
    an OSError with no finished file behind it still raises."""
    import radar2lidar.io_utils as io_utils

    src = write_synthetic(tmp_path / "d", frames=24)
    reference = load_prepared(run(src, tmp_path / "ref")[0])
    out, real_chmod = tmp_path / "out", io_utils.os.chmod
    pending = [True]

    def other_run_finishes_mid_write(path, mode, *a, **kw):
        if pending and ".d.chunks" in str(path) and "_0000016_0000024" in Path(path).name:
            pending.clear()
            monkeypatch.setattr(io_utils.os, "chmod", real_chmod)
            run(src, out)  # resumes from this run's first two chunks, then removes the folder
        return real_chmod(path, mode, *a, **kw)

    monkeypatch.setattr(io_utils.os, "chmod", other_run_finishes_mid_write)
    path, msgs = run(src, out)
    assert not pending  # the race happened
    assert any("up to date" in m for m in msgs)
    np.testing.assert_array_equal(load_prepared(path).radar_sc, reference.radar_sc)
    assert not (out / ".d.chunks").exists()

    def no_disk(*a, **kw):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(prep, "savez_atomic", no_disk)
    with pytest.raises(OSError, match="No space"):
        run(src, tmp_path / "full")


def test_two_workers_give_identical_output(tmp_path):
    src = write_synthetic(tmp_path / "d", frames=24)
    one = load_prepared(run(src, tmp_path / "w1")[0])
    two = load_prepared(run(src, tmp_path / "w2", workers=2)[0])
    np.testing.assert_array_equal(one.radar_sc, two.radar_sc)
    np.testing.assert_array_equal(one.lidar_sc, two.lidar_sc)
    assert one.lidar_sc.any() and one.radar_sc.any()


def test_bad_frames_fail_clearly_or_are_skipped(tmp_path):
    src = write_synthetic(tmp_path / "d", frames=12, bad_radar_frames=[4])
    with pytest.raises(DatasetError, match="truncated image") as e:
        run(src, tmp_path / "out")
    assert "radar/4.png" in str(e.value.path)
    path, msgs = run(src, tmp_path / "out", skip_bad_frames=True)
    p = load_prepared(path)
    assert len(p) == 11 and 4 not in p.frame_index.tolist()
    assert any("skipped 1 bad frames" in m for m in msgs)
    # Without --skip-bad-frames, neither that file nor its chunks may silently drop the frame.
    with pytest.raises(DatasetError, match="truncated image"):
        run(src, tmp_path / "out")
    path.unlink()
    with pytest.raises(DatasetError, match="truncated image"):
        run(src, tmp_path / "out")


def test_frames_without_lidar_nearby(tmp_path):
    # Lidar every 8 m, offset 4 m from the radar frames; with r_max = 1 m no window holds lidar.
    src = write_synthetic(tmp_path / "d", frames=8, lidar_hz=1.0)
    cfg = CFG.model_copy(update={"submap_max_distance": 1.0})
    with pytest.raises(DatasetError, match=r"radar frame 0 .*no lidar scan within 1.0 m"):
        run(src, tmp_path / "out", cfg=cfg)
    path, msgs = run(src, tmp_path / "out", cfg=cfg, skip_bad_frames=True)
    kept = load_prepared(path).frame_index.tolist()
    assert kept == [2, 6]  # the two frames that coincide with a lidar scan
    src = write_synthetic(tmp_path / "e", frames=2, lidar_hz=1.0)
    with pytest.raises(DatasetError, match="every frame is bad"):
        run(src, tmp_path / "out", cfg=cfg, skip_bad_frames=True)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ({"pose_count": 0}, "has no poses"),
        ({"pose_count": 7}, "pose file is shorter than the scans: 7 poses, 10 scans"),
        ({"no_lidar": True}, "no lidar"),
    ],
)
def test_bad_sequences_name_the_dataset(tmp_path, spec, message):
    src = write_synthetic(tmp_path / "d", frames=10, **spec)
    with pytest.raises(DatasetError, match=message) as e:
        run(src, tmp_path / "out")
    assert e.value.path == src


def test_cli_prepare_then_show(tmp_path, monkeypatch):
    src = write_synthetic(tmp_path / "drive", frames=9)
    runner = CliRunner()
    r = runner.invoke(app, ["prepare", str(tmp_path / "nope"), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "nope: does not exist" in " ".join(r.output.split())
    twin = write_synthetic(tmp_path / "other" / "drive", frames=3)
    r = runner.invoke(app, ["prepare", str(src), str(twin), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "two sequences named 'drive'" in " ".join(r.output.split())
    monkeypatch.setattr(prep, "open_dataset_default", open_synthetic)
    args = ["prepare", str(src), "--out", str(tmp_path / "out"), "--no-progress"]
    r = runner.invoke(app, [*args, "--set", "representation.submap_max_distance=30"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "out" / "drive.npz").is_file() and "ready" in r.output
    r = runner.invoke(app, [*args, "--set", "representation.submap_max_distance=30"])
    assert r.exit_code == 0 and "up to date" in " ".join(r.output.split())
    png = tmp_path / "frame.png"
    npz = str(tmp_path / "out" / "drive.npz")
    r = runner.invoke(app, ["show", npz, "--frame", "3", "--out", str(png)])
    assert r.exit_code == 0, r.output
    assert png.stat().st_size > 10_000


def test_figure_with_and_without_the_source(tmp_path, monkeypatch):
    import radar2lidar.preprocessing.source as source_mod
    from radar2lidar.plotting.prepared import draw_prepared_frame, prepared_frame_figure
    from radar2lidar.preprocessing.source import recompute_submap

    src = write_synthetic(tmp_path / "drive", frames=6)
    path, _ = run(src, tmp_path / "out")
    monkeypatch.setattr(source_mod, "open_dataset_default", open_synthetic)
    p = load_prepared(path)
    submap, note = recompute_submap(p, 2)
    assert submap is not None and len(submap) > 100 and note == ""
    assert len(prepared_frame_figure(p, 2, submap, note).axes) >= 3
    (src / "synthetic.json").unlink()
    src.rmdir()
    submap, note = recompute_submap(p, 2)
    assert submap is None and "not found" in note
    fig = prepared_frame_figure(p, 2, submap, note)
    assert "scan contexts only" in fig._suptitle.get_text()
    out = draw_prepared_frame(path, 2, tmp_path / "f.png")
    assert out.stat().st_size > 5_000
    with pytest.raises(DatasetError, match="out of range"):
        draw_prepared_frame(path, 99, tmp_path / "g.png")


def test_end_to_end_through_the_mulran_reader(tmp_path):
    """A drive written in the MulRan layout (PNG radar, Ouster .bin in the sensor frame, UTM
    poses), read by the real reader: radar and lidar must still land in the same cells."""
    from preprocessing_util import write_mulran_scene

    src = tmp_path / "KAIST_sim"
    write_mulran_scene(src, frames=10, lidar_hz=5.0)
    path = prep.prepare_sequence(src, tmp_path / "out", CFG, progress=False)
    p = load_prepared(path)
    assert len(p) == 10 and p.name == "KAIST_sim"
    radar, lidar = p.radar_sc > 120, p.lidar_sc > 0
    hit = (radar & lidar).sum() / radar.sum()
    assert hit > 0.6 and (np.roll(radar, 10, axis=2) & lidar).sum() / radar.sum() < hit / 3
    assert (np.roll(radar, 2, axis=2) & lidar).sum() < (radar & lidar).sum()


def test_real_oxford_sample_has_no_lidar(oxford_partial, tmp_path):
    with pytest.raises(DatasetError, match="no lidar") as e:
        prep.prepare_sequence(oxford_partial, tmp_path / "out", CFG, progress=False)
    assert e.value.path == oxford_partial


@pytest.mark.parametrize("layout", ["mulran", "oxford", "boreas"])
def test_end_to_end_on_a_tiny_simulated_drive(tmp_path, layout):
    """simulate -> the real reader -> prepare: radar and lidar agree, a mirror or turn does not."""
    from radar2lidar.config import load_config
    from radar2lidar.simulation.api import simulate

    sets = [f"simulation.layout={layout}", "simulation.sessions=1", "simulation.route_length=150"]
    sets += ["simulation.max_frames=8", "simulation.lidar_columns=900"]
    cfg = load_config("cpu", overrides=sets)
    session = simulate(cfg.simulation, tmp_path / "sim", progress=False)[0]
    p = load_prepared(prep.prepare_sequence(session, tmp_path / "out", cfg.representation))
    assert len(p) >= 8 and p.lidar_sc.any()
    radar, lidar = p.radar_sc > 120, p.lidar_sc > 0

    def agreement(r: np.ndarray) -> float:
        return float((r & lidar).sum() / r.sum())

    hit = agreement(radar)
    assert hit > 0.5
    assert agreement(np.roll(radar, 10, axis=2)) < hit / 2
    assert agreement(radar[:, :, ::-1]) < hit / 2
