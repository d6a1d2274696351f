"""Every bad input gets a DatasetError naming the file and the problem, never a wrong result."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from datasets_util import (
    mulran_polar_png,
    ouster_bin,
    oxford_power,
    oxford_radar_png,
    velodyne_bin,
    write_ins,
    write_mulran,
    write_oxford,
)
from PIL import Image

from radar2lidar.datasets.factory import detect_layout, open_dataset
from radar2lidar.datasets.mulran import MulRanSequence
from radar2lidar.datasets.oxford import OxfordSequence
from radar2lidar.errors import DatasetError


def _raises(fn, path: Path, *words: str) -> DatasetError:
    with pytest.raises(DatasetError) as info:
        fn()
    err = info.value
    assert err.path == path, f"error names {err.path}, expected {path}"
    for w in words:
        assert w in err.problem, f"{w!r} not in {err.problem!r}"
    return err


# --- images --------------------------------------------------------------------------------
def test_truncated_png(tmp_path: Path):
    stamps = write_oxford(tmp_path, n=2)
    f = tmp_path / "radar" / f"{stamps[1]}.png"
    data = f.read_bytes()
    f.write_bytes(data[: len(data) // 2])
    seq = OxfordSequence(tmp_path)
    seq.radar(0)  # the good frame still reads: errors are lazy, per frame
    _raises(lambda: seq.radar(1), f, "truncated")


def test_corrupt_png(tmp_path: Path):
    ns = write_mulran(tmp_path, n=1, lidar=False)
    f = tmp_path / "sensor_data" / "radar" / "polar" / f"{ns[0]}.png"
    f.write_bytes(b"\x89PNG\r\n\x1a\n" + b"garbage" * 50)
    _raises(lambda: MulRanSequence(tmp_path).radar(0), f, "corrupt")


def test_colour_png_rejected(tmp_path: Path):
    stamps = write_oxford(tmp_path, n=1)
    f = tmp_path / "radar" / f"{stamps[0]}.png"
    Image.new("RGB", (75, 400)).save(f)
    _raises(lambda: OxfordSequence(tmp_path).radar(0), f, "greyscale")


def test_mulran_polar_rotated_by_90_degrees(tmp_path: Path):
    ns = write_mulran(tmp_path, n=1, lidar=False)
    f = tmp_path / "sensor_data" / "radar" / "polar" / f"{ns[0]}.png"
    mulran_polar_png(f, np.ones((400, 3360), np.uint8))
    _raises(lambda: MulRanSequence(tmp_path).radar(0), f, "rotated by 90 degrees", "400 x 3360")


def test_mulran_polar_wrong_shape(tmp_path: Path):
    ns = write_mulran(tmp_path, n=1, lidar=False)
    f = tmp_path / "sensor_data" / "radar" / "polar" / f"{ns[0]}.png"
    mulran_polar_png(f, np.ones((3000, 400), np.uint8))
    err = _raises(lambda: MulRanSequence(tmp_path).radar(0), f, "wrong shape")
    assert "rotated" not in err.problem


def test_oxford_rotated_image(tmp_path: Path):
    stamps = write_oxford(tmp_path, n=1)
    f = tmp_path / "radar" / f"{stamps[0]}.png"
    Image.fromarray(np.ones((3779, 400), np.uint8), mode="L").save(f)
    _raises(lambda: OxfordSequence(tmp_path).radar(0), f, "wrong shape", "rotated")


def test_oxford_all_zero_azimuth_rows(tmp_path: Path):
    stamps = write_oxford(tmp_path, n=1)
    power = oxford_power(0, 64)
    power[[5, 6]] = 0
    f = tmp_path / "radar" / f"{stamps[0]}.png"
    oxford_radar_png(f, power, np.arange(400) + stamps[0])
    _raises(lambda: OxfordSequence(tmp_path).radar(0), f, "2 azimuth row(s) are all zero", "5")


def test_mulran_all_zero_azimuth_column(tmp_path: Path):
    ns = write_mulran(tmp_path, n=1, lidar=False)
    img = np.ones((3360, 400), np.uint8)
    img[:, 399] = 0
    f = tmp_path / "sensor_data" / "radar" / "polar" / f"{ns[0]}.png"
    mulran_polar_png(f, img)
    _raises(lambda: MulRanSequence(tmp_path).radar(0), f, "all zero", "399")


def test_missing_scan_file(tmp_path: Path):
    stamps = write_oxford(tmp_path, n=2)
    seq = OxfordSequence(tmp_path)
    _ = seq.timestamps
    f = tmp_path / "radar" / f"{stamps[1]}.png"
    f.unlink()
    _raises(lambda: seq.radar(1), f, "not found")


# --- point files ---------------------------------------------------------------------------
def test_bin_not_whole_points(tmp_path: Path):
    stamps = write_oxford(tmp_path, n=1)
    f = tmp_path / "velodyne_left" / f"{stamps[0]}.bin"
    f.parent.mkdir()
    f.write_bytes(np.zeros(10, np.float32).tobytes())  # 40 bytes = 2.5 points
    _raises(lambda: OxfordSequence(tmp_path).lidar_scan(0), f, "40 bytes", "whole number")


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nonfinite_points(tmp_path: Path, bad: float):
    write_mulran(tmp_path, n=1)
    f = next((tmp_path / "sensor_data" / "Ouster").glob("*.bin"))
    pts = np.ones((5, 4), np.float32)
    pts[3, 1] = bad
    ouster_bin(f, pts)
    _raises(lambda: MulRanSequence(tmp_path).lidar_scan(0), f, "NaN or inf", "point 3")


def test_nonfinite_velodyne_points(tmp_path: Path):
    stamps = write_oxford(tmp_path, n=1)
    f = tmp_path / "velodyne_left" / f"{stamps[0]}.bin"
    pts = np.ones((4, 4), np.float32)
    pts[2, 3] = np.nan
    velodyne_bin(f, pts)
    _raises(lambda: OxfordSequence(tmp_path, lidar="left").lidar_scan(0), f, "NaN", "point 2")


# --- pose files ----------------------------------------------------------------------------
def test_radar_frame_outside_odometry(tmp_path: Path):
    stamps = write_oxford(tmp_path, n=3)
    odo = tmp_path / "gt" / "radar_odometry.csv"
    lines = odo.read_text().splitlines()
    odo.write_text("\n".join(lines[:-1]) + "\n")  # the last scan loses its row
    _raises(lambda: OxfordSequence(tmp_path).poses, odo, "timestamps missing", str(stamps[2]))


def test_odometry_chain_broken(tmp_path: Path):
    write_oxford(tmp_path, n=4)
    odo = tmp_path / "gt" / "radar_odometry.csv"
    lines = odo.read_text().splitlines()
    odo.write_text("\n".join(lines[:2] + lines[3:]) + "\n")  # a middle row missing
    _raises(lambda: OxfordSequence(tmp_path).poses, odo, "line 3", "timestamps missing")


def test_odometry_out_of_order(tmp_path: Path):
    write_oxford(tmp_path, n=4)
    odo = tmp_path / "gt" / "radar_odometry.csv"
    lines = odo.read_text().splitlines()
    odo.write_text("\n".join([lines[0], lines[1], lines[3], lines[2]]) + "\n")
    _raises(lambda: OxfordSequence(tmp_path).poses, odo, "out of order", "line 4")


def test_odometry_truncated_row(tmp_path: Path):
    write_oxford(tmp_path, n=3)
    odo = tmp_path / "gt" / "radar_odometry.csv"
    odo.write_text(odo.read_text()[:-30])
    _raises(lambda: OxfordSequence(tmp_path).poses, odo, "line 3", "truncated")


def test_ins_out_of_order(tmp_path: Path):
    stamps = write_oxford(tmp_path, n=2)
    t = np.array([stamps[0] - 10, stamps[1] + 10, stamps[1]])
    write_ins(tmp_path, t, np.full(3, 5.7e6), np.full(3, 6.2e5), 0.0)
    ins = tmp_path / "gps" / "ins.csv"
    _raises(lambda: OxfordSequence(tmp_path).poses, ins, "out of order", "line 4")


def test_ins_forced_but_missing(tmp_path: Path):
    write_oxford(tmp_path, n=2)
    seq = OxfordSequence(tmp_path, pose_source="ins")
    _raises(lambda: seq.poses, tmp_path / "gps" / "ins.csv", "not found")


def test_no_pose_file_at_all(tmp_path: Path):
    write_oxford(tmp_path, n=2)
    (tmp_path / "gt" / "radar_odometry.csv").unlink()
    _raises(lambda: OxfordSequence(tmp_path).poses, tmp_path, "no poses")


def test_mulran_pose_out_of_order(tmp_path: Path):
    write_mulran(tmp_path, n=2, lidar=False)
    f = tmp_path / "global_pose.csv"
    lines = f.read_text().splitlines()
    lines[2], lines[3] = lines[3], lines[2]
    f.write_text("\n".join(lines) + "\n")
    _raises(lambda: MulRanSequence(tmp_path).poses, f, "out of order", "line 4")


def test_mulran_radar_outside_poses(tmp_path: Path):
    ns = write_mulran(tmp_path, n=2, lidar=False)
    f = tmp_path / "global_pose.csv"
    lines = f.read_text().splitlines()
    keep = [ln for ln in lines if int(ln.split(",")[0]) < ns[1]]
    f.write_text("\n".join(keep) + "\n")
    _raises(lambda: MulRanSequence(tmp_path).poses, f, "timestamps missing", "1 radar frame")


def test_mulran_pose_row_wrong_width(tmp_path: Path):
    write_mulran(tmp_path, n=1, lidar=False)
    f = tmp_path / "global_pose.csv"
    lines = f.read_text().splitlines()
    lines[1] = ",".join(lines[1].split(",")[:9])
    f.write_text("\n".join(lines) + "\n")
    _raises(lambda: MulRanSequence(tmp_path).poses, f, "line 2", "expected 13")


# --- folders -------------------------------------------------------------------------------
def test_empty_directory(tmp_path: Path):
    _raises(lambda: detect_layout(tmp_path), tmp_path, "empty directory", "looked for", "map.yaml")


def test_unrecognised_directory(tmp_path: Path):
    (tmp_path / "notes.txt").write_text("hi")
    _raises(lambda: open_dataset(tmp_path), tmp_path, "unrecognised", "notes.txt", "radar/")


def test_missing_path_and_file(tmp_path: Path):
    _raises(lambda: detect_layout(tmp_path / "nope"), tmp_path / "nope", "does not exist")
    f = tmp_path / "x.png"
    f.write_bytes(b"")
    _raises(lambda: detect_layout(f), f, "got a file")


def test_radar_folder_without_scans(tmp_path: Path):
    (tmp_path / "radar").mkdir()
    seq = open_dataset(tmp_path)
    _raises(lambda: seq.timestamps, tmp_path / "radar", "no <timestamp>.png")


def test_factory_detects_each_layout(tmp_path: Path):
    write_oxford(tmp_path / "ox", n=1)
    write_mulran(tmp_path / "mr", n=1, lidar=False)
    (tmp_path / "map").mkdir()
    (tmp_path / "map" / "map.yaml").write_text("image: map.png\n")
    assert detect_layout(tmp_path / "ox") == "oxford"
    assert detect_layout(tmp_path / "mr") == "mulran"
    assert detect_layout(tmp_path / "map") == "map"
    assert isinstance(open_dataset(tmp_path / "ox", pose_source="odometry"), OxfordSequence)
    assert isinstance(open_dataset(tmp_path / "mr"), MulRanSequence)
