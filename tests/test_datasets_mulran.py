"""MulRan reader on tiny folders written in MulRan's exact formats."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from datasets_util import mulran_polar_png, ouster_bin, write_mulran

from radar2lidar.datasets.mulran import MulRanSequence


def test_timestamps_ns_to_us(tmp_path: Path):
    ns = write_mulran(tmp_path, n=3)
    seq = MulRanSequence(tmp_path)
    assert seq.timestamps.dtype == np.int64
    np.testing.assert_array_equal(seq.timestamps, ns // 1000)
    assert seq.duration_s == pytest.approx(0.5)


def test_radar_polar_columns_are_clockwise_azimuths(tmp_path: Path):
    ns = write_mulran(tmp_path, n=1)
    img = np.ones((3360, 400), np.uint8)
    img[100, 7] = 255  # azimuth column 7, range row 100
    mulran_polar_png(tmp_path / "sensor_data" / "radar" / "polar" / f"{ns[0]}.png", img)
    scan = MulRanSequence(tmp_path).radar(0)
    assert scan.power.shape == (400, 3360) and scan.power.dtype == np.float32
    assert scan.power[7, 100] == 1.0 and scan.power.max() == 1.0
    assert scan.power.min() == pytest.approx(1 / 255)
    assert scan.bearings[0] == 0.0
    assert scan.bearings[7] == pytest.approx(-2 * np.pi * 7 / 400)  # clockwise from forward
    assert (np.diff(scan.bearings) < 0).all()
    assert scan.range_resolution == pytest.approx(0.0595)
    assert scan.timestamp == ns[0] // 1000


def test_poses_shifted_to_shared_local_origin_without_precision_loss(tmp_path: Path):
    utm = (353_123.456789, 4_026_789.123456)
    write_mulran(tmp_path, n=3, utm=utm, speed=4.0)
    seq = MulRanSequence(tmp_path)
    p = seq.poses
    assert seq.utm_origin == (350_000.0, 4_020_000.0)
    np.testing.assert_allclose(p[:, 0], 3_123.456789 + 4.0 * 0.25 * np.arange(3), atol=1e-7)
    np.testing.assert_allclose(p[:, 1], 6_789.123456, atol=1e-7)
    np.testing.assert_allclose(p[:, 2], 0.0, atol=1e-12)
    # a later session of the same place, 3 km away, keeps the same origin
    other = tmp_path / "session2"
    write_mulran(other, n=2, utm=(356_000.0, 4_025_000.0), lidar=False)
    assert MulRanSequence(other).poses[0, 0] == pytest.approx(6_000.0)
    assert MulRanSequence(other).radar_mount.yaw == pytest.approx(np.deg2rad(0.9))


def test_yaw_from_rotation_matrix(tmp_path: Path):
    ns = write_mulran(tmp_path, n=1, lidar=False)
    yaw = 0.7
    c, s = np.cos(yaw), np.sin(yaw)
    rows = []
    for t in (ns[0] - 10**8, ns[0] + 10**8):
        m = [c, -s, 0, 353_000.0, s, c, 0, 4_026_000.0, 0, 0, 1, 0]
        rows.append(",".join([str(int(t))] + [repr(float(v)) for v in m]))
    (tmp_path / "global_pose.csv").write_text("\n".join(rows) + "\n")
    assert MulRanSequence(tmp_path).poses[0, 2] == pytest.approx(yaw)


def test_ouster_points_in_base_frame(tmp_path: Path):
    write_mulran(tmp_path, n=2)
    seq = MulRanSequence(tmp_path)
    assert seq.has_lidar and len(seq.lidar_timestamps) == 2
    cloud = seq.lidar_scan(seq.nearest_lidar(1))
    assert cloud.shape == (2, 4) and cloud.dtype == np.float32
    np.testing.assert_allclose(cloud[0, :3], [1.7042, -0.021, 1.8047], atol=1e-5)
    # Ouster +x faces backwards (yaw 179.6654 deg)
    yaw = np.deg2rad(179.6654)
    expect = [1.7042 + 10 * np.cos(yaw), -0.021 + 10 * np.sin(yaw), 1.8047]
    np.testing.assert_allclose(cloud[1, :3], expect, atol=1e-3)
    np.testing.assert_array_equal(cloud[:, 3], [7, 9])
    assert seq.lidar_poses.shape == (2, 3) and np.isfinite(seq.lidar_poses).all()


def test_interleaved_not_channel_major(tmp_path: Path):
    write_mulran(tmp_path, n=1)
    pts = np.arange(12, dtype=np.float32).reshape(3, 4)
    f = next((tmp_path / "sensor_data" / "Ouster").glob("*.bin"))
    ouster_bin(f, pts)
    seq = MulRanSequence(tmp_path)
    raw = seq.lidar_scan(seq.nearest_lidar(0))
    np.testing.assert_array_equal(raw[:, 3], [3, 7, 11])  # intensity is every 4th value


def test_no_lidar_folder(tmp_path: Path):
    write_mulran(tmp_path, n=1, lidar=False)
    seq = MulRanSequence(tmp_path)
    assert not seq.has_lidar
    with pytest.raises(IndexError):
        seq.lidar_scan(seq.nearest_lidar(0))


def test_lidar_outside_pose_span_left_out(tmp_path: Path):
    ns = write_mulran(tmp_path, n=2)
    ouster_bin(tmp_path / "sensor_data" / "Ouster" / f"{ns[-1] + 10**9}.bin", np.zeros((1, 4)))
    seq = MulRanSequence(tmp_path)
    assert len(seq.lidar_timestamps) == 2 and seq.lidar_without_pose == 1
    assert np.isfinite(seq.lidar_poses).all()


def test_radar_and_lidar_walls_line_up(tmp_path: Path):
    """A wall 10 m to the left: radar written as MulRan columns (clockwise from the radar's
    forward, radar yawed 0.9 deg), lidar in the Ouster frame; both read back at y = +10 m."""
    from radar2lidar.datasets.conventions import MULRAN_OUSTER, MULRAN_RADAR, transform_matrix
    from radar2lidar.preprocessing.cartesian import radar_to_cartesian

    ns = write_mulran(tmp_path, n=1, lidar=False)
    ty, yaw = MULRAN_RADAR[1], MULRAN_RADAR[5]
    phi = -2 * np.pi * np.arange(400) / 400  # CCW bearing of each column in the radar frame
    s = np.sin(phi + yaw)
    with np.errstate(divide="ignore"):
        r = (10.0 - ty) / s
    hit = (s > 0.3) & (r < 3360 * 0.0595)
    img = np.full((3360, 400), 5, np.uint8)
    img[(r[hit] / 0.0595).astype(int), np.nonzero(hit)[0]] = 255
    mulran_polar_png(tmp_path / "sensor_data" / "radar" / "polar" / f"{ns[0]}.png", img)
    xs = np.linspace(-15, 15, 31)
    wall = np.column_stack([xs, np.full_like(xs, 10.0), np.full_like(xs, 1.0), np.ones_like(xs)])
    ouster = np.linalg.solve(transform_matrix(MULRAN_OUSTER), wall.T).T
    ouster_bin(tmp_path / "sensor_data" / "Ouster" / f"{ns[0] + 1000}.bin", ouster)

    seq = MulRanSequence(tmp_path)
    np.testing.assert_allclose(seq.lidar_scan(seq.nearest_lidar(0))[:, 1], 10.0, atol=1e-4)
    cell = 0.05
    cart = radar_to_cartesian(seq.radar(0), seq.radar_mount, max_range=20.0, cell=cell)
    rows, cols = np.nonzero(cart > 0.9)
    centres = 20.0 - (np.arange(cart.shape[0]) + 0.5) * cell
    assert len(rows) > 50 and centres[cols].min() > 9.5
    assert np.median(centres[cols]) == pytest.approx(10.0, abs=0.08)
    assert centres[rows].min() < -5 and centres[rows].max() > 5
