"""Oxford reader: real scans (timestamps, bearings, shapes, odometry poses) and written formats."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from datasets_util import velodyne_bin, write_ins, write_oxford

from radar2lidar.datasets import conventions as cv
from radar2lidar.datasets.oxford import OxfordSequence
from radar2lidar.geometry import relative


# --- real scans ----------------------------------------------------------------------------
@pytest.fixture
def real_seq(oxford_partial: Path) -> OxfordSequence:
    return OxfordSequence(oxford_partial)


def test_real_timestamps_match_index_file(real_seq: OxfordSequence, oxford_partial: Path):
    listed = np.loadtxt(oxford_partial / "radar.timestamps", dtype=np.int64)[:, 0]
    assert real_seq.timestamps.dtype == np.int64
    np.testing.assert_array_equal(real_seq.timestamps, listed)
    assert len(real_seq) == 11
    assert (np.diff(real_seq.timestamps) > 0).all()
    # 4 Hz radar
    assert np.allclose(np.diff(real_seq.timestamps), 250_000, rtol=0.02)


def test_real_radar_shape_range_and_first_azimuth(real_seq: OxfordSequence):
    scan = real_seq.radar(0)
    assert scan.power.shape == (400, 3768) and scan.power.dtype == np.float32
    assert scan.power.min() >= 0.0 and scan.power.max() <= 1.0
    assert scan.range_resolution == pytest.approx(0.0432)
    assert scan.timestamp == real_seq.timestamps[0]
    az_ts = real_seq.azimuth_timestamps(0)
    assert az_ts[0] == real_seq.timestamps[0]  # the file name is the first azimuth's time
    assert (np.diff(az_ts) > 0).all() and az_ts[-1] < real_seq.timestamps[1]


def test_real_bearings_clockwise_over_400_azimuths(real_seq: OxfordSequence):
    for i in (0, 5, 10):
        b = real_seq.radar(i).bearings
        assert b.shape == (400,)
        step = np.diff(b)
        assert (step < 0).all()  # clockwise spin -> decreasing CCW bearings
        assert np.allclose(step, -2 * np.pi / 400, atol=2 * np.pi / 5600 + 1e-9)
        assert -2 * np.pi < b[-1] < b[0] <= 0.0
        assert b[0] - b[-1] == pytest.approx(2 * np.pi * 399 / 400, abs=0.01)


def test_real_documented_range_resolution(oxford_partial: Path):
    seq = OxfordSequence(oxford_partial, range_resolution=cv.OXFORD_RANGE_RESOLUTION_DOC)
    assert seq.radar(0).range_resolution == pytest.approx(0.0438)
    assert seq.radar(0).max_range == pytest.approx(3768 * 0.0438)


def test_real_poses_are_the_chained_odometry(real_seq: OxfordSequence, oxford_partial: Path):
    """Relative pose between consecutive frames equals their odometry row, mirrored to y-left."""
    with open(oxford_partial / "gt" / "radar_odometry.csv") as f:
        rows = {int(r["source_radar_timestamp"]): r for r in csv.DictReader(f)}
    assert real_seq.pose_source == "odometry"
    poses = real_seq.poses
    assert poses.shape == (11, 3) and poses.dtype == np.float64
    rel = relative(poses[:-1], poses[1:])
    for k in range(10):
        r = rows[int(real_seq.timestamps[k + 1])]
        assert int(r["destination_radar_timestamp"]) == real_seq.timestamps[k]
        expect = [float(r["x"]), -float(r["y"]), -float(r["yaw"])]
        np.testing.assert_allclose(rel[k], expect, atol=1e-9)
    # driving forward: about 2 m per scan, about 20 m over the 11 scans
    assert (rel[:, 0] > 1.0).all()
    assert 15.0 < real_seq.length_m < 25.0


def test_real_radar_mount_in_our_frame(real_seq: OxfordSequence):
    m = real_seq.radar_mount
    assert (m.x, m.y, m.z) == pytest.approx((-0.71813, -0.12, 0.54479))
    assert m.yaw == pytest.approx(0.0)


def test_real_has_no_lidar(real_seq: OxfordSequence):
    assert not real_seq.has_lidar
    with pytest.raises(IndexError):
        real_seq.lidar_scan(real_seq.nearest_lidar(0))


# --- written formats -----------------------------------------------------------------------
def test_odometry_turn_right_is_negative_yaw(tmp_path: Path):
    # Oxford: y right, yaw clockwise. Turning right while moving forward.
    write_oxford(tmp_path, n=3, odometry=[(1.0, 0.1, 0.2), (1.0, 0.1, 0.2)])
    p = OxfordSequence(tmp_path).poses
    np.testing.assert_allclose(p[1], [1.0, -0.1, -0.2], atol=1e-12)
    assert p[2, 1] < p[1, 1] and p[2, 2] == pytest.approx(-0.4)


def test_velodyne_points_in_vehicle_frame(tmp_path: Path):
    stamps = write_oxford(tmp_path, n=2)
    # origin of the left Velodyne, and a point 10 m along its own +x (which faces backwards)
    pts = np.array([[0, 0, 0, 1], [10, 0, 0, 2]], np.float32)
    velodyne_bin(tmp_path / "velodyne_left" / f"{stamps[0] + 1000}.bin", pts)
    velodyne_bin(tmp_path / "velodyne_left" / f"{stamps[1] - 1000}.bin", pts)
    seq = OxfordSequence(tmp_path, lidar="left")
    assert seq.has_lidar and len(seq.lidar_timestamps) == 2
    cloud = seq.lidar_scan(seq.nearest_lidar(1))
    assert cloud.shape == (2, 4) and cloud.dtype == np.float32
    # extrinsics (-0.60072, -0.34077, -0.26837) in x fwd / y right / z down -> ours
    np.testing.assert_allclose(cloud[0, :3], [-0.60072, 0.34077, 0.26837], atol=1e-5)
    assert cloud[1, 0] == pytest.approx(-0.60072 - 10 * np.cos(0.041998), abs=0.05)
    assert abs(cloud[1, 1] - 0.34077) < 0.1  # yaw ~ pi: stays on the left
    np.testing.assert_array_equal(cloud[:, 3], [1, 2])
    assert seq.nearest_lidar(1) == 1


def test_velodyne_both_merges_nearest_right_scan(tmp_path: Path):
    stamps = write_oxford(tmp_path, n=2)
    left = np.array([[1, 2, 3, 4]], np.float32)
    right = np.array([[5, 6, 7, 8], [1, 1, 1, 1]], np.float32)
    for t in stamps:
        velodyne_bin(tmp_path / "velodyne_left" / f"{t + 1000}.bin", left)
        velodyne_bin(tmp_path / "velodyne_right" / f"{t + 20000}.bin", right)
    both = OxfordSequence(tmp_path).lidar_scan(0)
    assert both.shape == (3, 4)
    right_only = OxfordSequence(tmp_path, lidar="right").lidar_scan(0)
    assert right_only.shape == (2, 4)
    np.testing.assert_allclose(both[1:], right_only)
    assert not OxfordSequence(tmp_path, lidar="none").has_lidar


def test_ins_poses_north_west_and_lever_arm(tmp_path: Path):
    stamps = write_oxford(tmp_path, n=3)
    t = np.arange(stamps[0] - 100_000, stamps[-1] + 200_000, 20_000)
    north = 5_736_000.5 + 4.0 * (t - stamps[0]) / 1e6  # heading north at 4 m/s
    write_ins(tmp_path, t, north, np.full(len(t), 619_890.25), 0.0)
    seq = OxfordSequence(tmp_path)  # auto: INS preferred when present
    assert seq.pose_source == "ins"
    p = seq.poses
    assert seq.utm_origin == (5_730_000.0, 610_000.0)  # set once the poses are read
    # The INS sits at (-1.7132, -0.1181) yawed -0.005 rad in our vehicle frame, so the vehicle
    # origin is R(0.005) @ (1.7132, 0.1181) ahead/left of the INS and yawed +0.005 (heading 0).
    c, s_ = np.cos(0.005), np.sin(0.005)
    lever = np.array([c * 1.7132 - s_ * 0.1181, s_ * 1.7132 + c * 0.1181])
    np.testing.assert_allclose(p[:, 0], 6000.5 + 4.0 * np.arange(3) * 0.25 + lever[0], atol=1e-6)
    np.testing.assert_allclose(p[:, 1], -9890.25 + lever[1], atol=1e-6)
    np.testing.assert_allclose(p[:, 2], 0.005, atol=1e-9)
    odo = OxfordSequence(tmp_path, pose_source="odometry")
    assert odo.pose_source == "odometry"
    np.testing.assert_allclose(odo.poses[:, 0], [0, 1, 2])


def test_ins_heading_east_is_minus_y(tmp_path: Path):
    stamps = write_oxford(tmp_path, n=2)
    t = np.array([stamps[0] - 10, stamps[-1] + 10])
    east = 619_000.0 + np.array([0.0, 5.0])
    write_ins(tmp_path, t, np.full(2, 5_736_000.0), east, np.pi / 2)
    seq = OxfordSequence(tmp_path, pose_source="ins", utm_origin=(5_736_000.0, 619_000.0))
    p = seq.poses
    assert p[0, 2] == pytest.approx(-np.pi / 2 + 0.005)  # INS heading east, less mount yaw
    assert p[1, 1] < p[0, 1]  # moving east = towards -y
    assert p[1, 0] == pytest.approx(p[0, 0], abs=1e-6)


def test_lidar_outside_pose_span_left_out_and_counted(tmp_path: Path):
    stamps = write_oxford(tmp_path, n=2)
    for t in (stamps[0] - 500_000, stamps[0] + 1000, stamps[1] + 900_000):
        velodyne_bin(tmp_path / "velodyne_left" / f"{t}.bin", np.zeros((1, 4)))
    seq = OxfordSequence(tmp_path, lidar="left")
    np.testing.assert_array_equal(seq.lidar_timestamps, [stamps[0] + 1000])
    assert seq.lidar_without_pose == 2
    assert np.isfinite(seq.lidar_poses).all() and seq.lidar_poses.shape == (1, 3)
    assert seq.summary()["lidar_without_pose_frames"] == 2


def test_radar_and_lidar_walls_line_up(tmp_path: Path):
    """A wall 10 m to the left, written in Oxford's own conventions for each sensor (radar:
    encoder angle clockwise towards +y right; lidar: SDK extrinsics, x fwd / y right / z down),
    reads back on the same line y = +10 m of our vehicle frame."""
    from datasets_util import oxford_radar_png

    from radar2lidar.datasets.conventions import OXFORD_RADAR, transform_matrix
    from radar2lidar.preprocessing.cartesian import radar_to_cartesian

    stamps = write_oxford(tmp_path, n=2, bins=600)
    res = cv.OXFORD_RANGE_RESOLUTION_SDK
    enc = np.round(np.arange(400) * 5600 / 400).astype(np.uint16)
    theta = enc / 5600 * 2 * np.pi
    wall_y_radar = -10.0 - OXFORD_RADAR[1]  # wall at y_oxford = -10 (left), radar at y = +0.12
    power = np.full((400, 600), 5, np.uint8)
    with np.errstate(divide="ignore"):
        r = wall_y_radar / np.sin(theta)
    hit = (np.sin(theta) < -0.3) & (r < 600 * res)
    power[np.nonzero(hit)[0], (r[hit] / res).astype(int)] = 255
    oxford_radar_png(tmp_path / "radar" / f"{stamps[0]}.png", power, stamps[0] + np.arange(400))

    xs = np.linspace(-15, 15, 61)
    wall_ox = np.column_stack(
        [xs, np.full_like(xs, -10.0), np.full_like(xs, -0.5), np.ones_like(xs)]
    )
    velo = np.linalg.solve(transform_matrix(cv.OXFORD_VELODYNE_LEFT), wall_ox.T).T
    velo[:, 3] = 50.0
    velodyne_bin(tmp_path / "velodyne_left" / f"{stamps[0] + 500}.bin", velo)

    seq = OxfordSequence(tmp_path, lidar="left")
    cloud = seq.lidar_scan(seq.nearest_lidar(0))
    np.testing.assert_allclose(cloud[:, 1], 10.0, atol=1e-4)
    np.testing.assert_allclose(cloud[:, 2], 0.5, atol=1e-4)

    cell = 0.05
    img = radar_to_cartesian(seq.radar(0), seq.radar_mount, max_range=20.0, cell=cell)
    rows, cols = np.nonzero(img > 0.9)
    centres = 20.0 - (np.arange(img.shape[0]) + 0.5) * cell
    assert len(rows) > 50
    assert np.median(centres[cols]) == pytest.approx(10.0, abs=0.06)  # y: left, mount applied
    assert centres[rows].min() < -5 and centres[rows].max() > 5  # a wall along x
