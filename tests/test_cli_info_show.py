"""`radar2lidar info` and `show` on the real samples and on written folders."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from datasets_util import velodyne_bin, write_mulran, write_oxford
from PIL import Image
from typer.testing import CliRunner

from radar2lidar.cli.main import app
from radar2lidar.datasets.base import Mount, RadarScan
from radar2lidar.preprocessing.cartesian import radar_to_cartesian

runner = CliRunner()


def _ok(args: list[str]) -> str:
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    return " ".join(r.output.split())  # rich wraps long lines


def test_info_real_oxford(oxford_partial: Path):
    out = _ok(["info", str(oxford_partial)])
    assert "oxford" in out and "radar frames" in out and "11" in out
    assert "2019-01-10 14:37:26" in out and "km" in out and "odometry" in out


def test_info_real_map(real_maps: Path):
    out = _ok(["info", str(real_maps / "oxford")])
    assert "8000 x 8000 px" in out and "2000 x 2000 m" in out
    for name in ("seq01", "seq02", "seq07", "seq08", "seq09", "seq10"):
        assert name in out
    assert "8866" in out


def test_info_written_mulran(tmp_path: Path):
    write_mulran(tmp_path, n=2)
    out = _ok(["info", str(tmp_path)])
    assert "mulran" in out and "lidar frames" in out


def test_info_oxford_lidar_counts_per_velodyne(tmp_path: Path):
    write_oxford(tmp_path, n=3, lidar=True)
    out = _ok(["info", str(tmp_path)])
    assert "velodyne left frames │ 3" in out and "velodyne right frames │ 3" in out
    assert "0.002 km" in out  # 2 x 1 m of odometry


def test_info_without_poses_still_describes_the_folder(tmp_path: Path):
    write_oxford(tmp_path, n=3)
    (tmp_path / "gt" / "radar_odometry.csv").unlink()
    out = _ok(["info", str(tmp_path)])
    assert "radar frames │ 3" in out and "unknown (no usable poses)" in out
    assert "no poses" in out


def test_info_rejects_unknown_pose_source(oxford_partial: Path):
    r = runner.invoke(app, ["info", str(oxford_partial), "--pose-source", "gps"])
    assert r.exit_code == 2 and "Traceback" not in r.output


def test_info_empty_dir_is_one_red_line(tmp_path: Path):
    r = runner.invoke(app, ["info", str(tmp_path)])
    assert r.exit_code == 2
    text = " ".join(r.output.split())
    assert "empty directory" in text and "Traceback" not in text


def test_show_real_oxford_radar_only(oxford_partial: Path, tmp_path: Path):
    out = tmp_path / "f.png"
    text = _ok(["show", str(oxford_partial), "--frame", "3", "--out", str(out)])
    assert "radar only" in text
    with Image.open(out) as im:
        assert im.format == "PNG" and im.size[0] > 300


def test_show_frame_out_of_range(oxford_partial: Path, tmp_path: Path):
    r = runner.invoke(app, ["show", str(oxford_partial), "--frame", "11", "--out", "x.png"])
    assert r.exit_code == 2 and "out of range" in " ".join(r.output.split())


def test_show_with_lidar(tmp_path: Path):
    stamps = write_oxford(tmp_path / "ox", n=2, bins=400)
    pts = np.array([[5, 0, 0, 1], [0, 5, 0, 1]], np.float32)
    velodyne_bin(tmp_path / "ox" / "velodyne_left" / f"{stamps[0] + 100}.bin", pts)
    out = tmp_path / "f.png"
    text = _ok(["show", str(tmp_path / "ox"), "--out", str(out), "--max-range", "20"])
    assert "lidar scan 0" in text and "2 pts" in text
    assert out.is_file()


def test_show_an_npz_that_is_not_prepared_is_a_clean_error(tmp_path: Path):
    f = tmp_path / "p.npz"
    np.savez(f, a=np.zeros(1))
    r = runner.invoke(app, ["show", str(f), "--out", str(tmp_path / "o.png")])
    assert r.exit_code == 2 and "p.npz" in " ".join(r.output.split()), r.output
    assert not (tmp_path / "o.png").exists()


def test_radar_to_cartesian_geometry():
    """A bright patch at bearing +90 deg (left), 10 m, lands left of the vehicle."""
    power = np.zeros((400, 200), np.float32)
    bearings = -2 * np.pi * np.arange(400) / 400  # clockwise
    az = 300  # -270 deg == +90 deg CCW == left
    power[az - 4 : az + 5, 95:105] = 1.0  # 9.5 to 10.5 m at 0.1 m per bin
    scan = RadarScan(power, bearings, 0.1, 0)
    img = radar_to_cartesian(scan, Mount(), max_range=20.0, cell=0.5)
    centres = 20.0 - (np.arange(img.shape[0]) + 0.5) * 0.5

    def centroid(im: np.ndarray) -> tuple[float, float]:
        r, c = np.nonzero(im)
        return float(centres[r].mean()), float(centres[c].mean())

    assert img.max() == 1.0
    x, y = centroid(img)
    assert abs(x) < 0.3 and abs(y - 10.0) < 0.3  # x ~ 0, y ~ +10: left
    # a mount 2 m ahead shifts the picture forward
    x2, y2 = centroid(radar_to_cartesian(scan, Mount(x=2.0), max_range=20.0, cell=0.5))
    assert abs(x2 - 2.0) < 0.3 and abs(y2 - 10.0) < 0.3


def test_show_needs_no_pose_file(tmp_path: Path):
    stamps = write_oxford(tmp_path, n=2)
    (tmp_path / "gt" / "radar_odometry.csv").unlink()
    velodyne_bin(tmp_path / "velodyne_left" / f"{stamps[1]}.bin", np.ones((3, 4), np.float32))
    text = _ok(["show", str(tmp_path), "--frame", "1", "--out", str(tmp_path / "o.png")])
    assert "lidar scan 0" in text and "3 pts" in text


def test_show_on_map_folder_is_a_clear_error(real_maps: Path, tmp_path: Path):
    r = runner.invoke(app, ["show", str(real_maps / "kaist"), "--out", str(tmp_path / "o.png")])
    assert r.exit_code == 2 and "not a sensor recording" in " ".join(r.output.split())
