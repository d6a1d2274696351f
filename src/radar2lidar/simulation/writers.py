"""Write simulated sessions in the real datasets' on-disk layouts (MulRan, Oxford and Boreas;
ROS bags in `rosbag_writer`).

The simulator works in our vehicle frame (x forward, y left, z up, origin `base_height` above
the ground); writers apply the inverse of the published extrinsics that the readers apply, so
a reader recovers the simulator's frames exactly. Positions get a UTM-like offset so readers
exercise their float64 precision path; `reader_offset` says where the readers' default origin
(the pose rounded down to a 10 km grid) puts the world frame.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
from isal import isal_zlib

from radar2lidar.datasets import conventions as cv
from radar2lidar.datasets.base import Mount
from radar2lidar.datasets.fileio import planar_mount
from radar2lidar.geometry import compose, interpolate_poses, relative
from radar2lidar.simulation.radar_model import (
    BOREAS_RADAR_MODEL,
    MULRAN_RADAR_MODEL,
    OXFORD_RADAR_MODEL,
    RadarModel,
)
from radar2lidar.simulation.rosbag_writer import Rosbag1Writer, Rosbag2Writer


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def png_bytes(img: np.ndarray) -> bytes:
    """An 8-bit greyscale PNG deflated by ISA-L at level 1: on radar scans (mostly small codes)
    3x faster than zlib's Huffman-only mode, which was 10x faster than zlib level 1, at about
    half the raw size. Any PNG reader inflates it."""
    img = np.ascontiguousarray(img, dtype=np.uint8)
    h, w = img.shape
    raw = np.empty((h, w + 1), np.uint8)
    raw[:, 0] = 0  # filter type None per row
    raw[:, 1:] = img
    idat = isal_zlib.compress(raw.data, 1)
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", idat) + _chunk(b"IEND", b"")
    )


def _png(path: Path, img: np.ndarray) -> None:
    path.write_bytes(png_bytes(img))


def _points_file(path: Path, points: np.ndarray) -> None:
    """Raw little-endian float32, row-major. Through write_bytes rather than ndarray.tofile, so
    every output takes a write route the full-disk test can fail."""
    path.write_bytes(np.ascontiguousarray(points, "<f4").tobytes())


class MulRanWriter:
    """`sensor_data/radar/polar/<ns>.png`, `sensor_data/Ouster/<ns>.bin`, `global_pose.csv`."""

    layout = "mulran"
    radar_model: RadarModel = MULRAN_RADAR_MODEL
    base_height = 0.0  # MulRan's base frame sits on the ground
    easting0, northing0 = 355_000.0, 4_005_000.0  # mid-cell of the readers' 10 km grid
    reader_offset = (5_000.0, 5_000.0)  # world (x, y) + this = reader pose with default origin
    utm_origin = (355_000.0, 4_005_000.0)  # pass to the reader to get the world frame exactly

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.lidar_to_vehicle = cv.transform_matrix(cv.MULRAN_OUSTER)
        self.radar_mount: Mount = planar_mount(cv.transform_matrix(cv.MULRAN_RADAR))
        self.radar_dir = self.root / "sensor_data" / "radar" / "polar"
        self.lidar_dir = self.root / "sensor_data" / "Ouster"
        self.radar_dir.mkdir(parents=True, exist_ok=True)
        self.lidar_dir.mkdir(parents=True, exist_ok=True)

    @property
    def lidar_mount(self) -> Mount:
        return planar_mount(self.lidar_to_vehicle)

    def write_radar(self, ts_us: int, scan: np.ndarray) -> int:
        _png(self.radar_dir / f"{ts_us * 1000}.png", scan.T)  # range rows x azimuth columns
        return scan.nbytes

    def write_lidar(self, ts_us: int, points_vehicle: np.ndarray) -> int:
        pts = _to_sensor(points_vehicle, self.lidar_to_vehicle)
        _points_file(self.lidar_dir / f"{ts_us * 1000}.bin", pts)
        return pts.nbytes

    def finish(
        self,
        radar_ts: np.ndarray,
        radar_poses: np.ndarray,
        lidar_ts: np.ndarray,
        dense_ts: np.ndarray,
        dense_poses: np.ndarray,
    ) -> None:
        c, s = np.cos(dense_poses[:, 2]), np.sin(dense_poses[:, 2])
        z = np.zeros_like(c)
        rows = np.column_stack(
            [
                c,
                -s,
                z,
                dense_poses[:, 0] + self.easting0,
                s,
                c,
                z,
                dense_poses[:, 1] + self.northing0,
                z,
                z,
                z + 1,
                z,
            ]
        )
        lines = [
            f"{int(t) * 1000}," + ",".join(f"{v:.6f}" for v in r)
            for t, r in zip(dense_ts, rows, strict=True)
        ]
        (self.root / "global_pose.csv").write_text("\n".join(lines) + "\n")


class OxfordWriter:
    """`radar/<us>.png` with metadata columns, `velodyne_left/<us>.bin`, timestamps files,
    `gt/radar_odometry.csv` and `gps/ins.csv` (NED northing/easting/yaw)."""

    layout = "oxford"
    radar_model: RadarModel = OXFORD_RADAR_MODEL
    base_height = 1.5  # Oxford's vehicle frame is the stereo camera, ~1.5 m above the road
    northing0, easting0 = 5_735_000.0, 625_000.0
    reader_offset = (5_000.0, -5_000.0)
    utm_origin = (5_735_000.0, 625_000.0)  # (northing, easting), as the Oxford reader takes it

    @staticmethod
    def radar_mount_static() -> Mount:
        from radar2lidar.datasets.oxford import OxfordSequence

        return OxfordSequence.radar_mount

    def __init__(self, root: Path) -> None:
        from radar2lidar.datasets.oxford import VELODYNE_TO_VEHICLE

        self.root = Path(root)
        self.lidar_to_vehicle = VELODYNE_TO_VEHICLE["left"]
        self.radar_mount = self.radar_mount_static()
        m = cv.OXFORD_TO_OURS @ cv.transform_matrix(cv.OXFORD_INS) @ cv.OXFORD_TO_OURS
        ins = planar_mount(m)
        self.ins_mount = np.array([ins.x, ins.y, ins.yaw])
        for d in ("radar", "velodyne_left", "gt", "gps"):
            (self.root / d).mkdir(parents=True, exist_ok=True)

    @property
    def lidar_mount(self) -> Mount:
        return planar_mount(self.lidar_to_vehicle)

    def write_radar(self, ts_us: int, scan: np.ndarray) -> int:
        n_az = scan.shape[0]
        meta = np.zeros((n_az, 11), np.uint8)
        az_ts = ts_us + np.arange(n_az, dtype=np.int64) * (cv.NAVTECH_SWEEP_US // n_az)
        meta[:, :8] = az_ts.astype("<i8").view(np.uint8).reshape(n_az, 8)
        enc = (np.arange(n_az) * cv.OXFORD_ENCODER_SIZE // n_az).astype("<u2")
        meta[:, 8:10] = enc.view(np.uint8).reshape(n_az, 2)
        meta[:, 10] = 255
        _png(self.root / "radar" / f"{ts_us}.png", np.concatenate([meta, scan], axis=1))
        return scan.nbytes + meta.nbytes

    def write_lidar(self, ts_us: int, points_vehicle: np.ndarray) -> int:
        pts = _to_sensor(points_vehicle, self.lidar_to_vehicle)
        _points_file(self.root / "velodyne_left" / f"{ts_us}.bin", pts.T)
        return pts.nbytes

    def finish(
        self,
        radar_ts: np.ndarray,
        radar_poses: np.ndarray,
        lidar_ts: np.ndarray,
        dense_ts: np.ndarray,
        dense_poses: np.ndarray,
    ) -> None:
        (self.root / "radar.timestamps").write_text("".join(f"{t} 1\n" for t in radar_ts))
        (self.root / "velodyne_left.timestamps").write_text("".join(f"{t} 1\n" for t in lidar_ts))
        rel = relative(radar_poses[:-1], radar_poses[1:])  # later scan in the earlier one's frame
        head = (
            "source_timestamp,destination_timestamp,x,y,z,roll,pitch,yaw,"
            "source_radar_timestamp,destination_radar_timestamp"
        )
        rows = [head]
        mid = cv.NAVTECH_SWEEP_US // 2  # odometry is stamped at mid-sweep
        for k in range(len(rel)):
            src, dst = int(radar_ts[k + 1]), int(radar_ts[k])
            x, y, yaw = rel[k]
            rows.append(
                f"{src + mid},{dst + mid},{x:.6f},{-y:.6f},0.000000,"
                f"0.000000,0.000000,{-yaw:.6f},{src},{dst}"
            )
        (self.root / "gt" / "radar_odometry.csv").write_text("\n".join(rows) + "\n")
        ins = compose(dense_poses, self.ins_mount)  # the INS unit's own pose, ours
        north = ins[:, 0] + self.northing0
        east = self.easting0 - ins[:, 1]
        head = (
            "timestamp,ins_status,latitude,longitude,altitude,northing,easting,down,utm_zone,"
            "velocity_north,velocity_east,velocity_down,roll,pitch,yaw"
        )
        lines = [head] + [
            f"{int(t)},INS_SOLUTION_GOOD,0.0,0.0,0.0,{n:.6f},{e:.6f},0.0,30U,0.0,0.0,0.0,0.0,0.0,"
            f"{-yaw:.6f}"
            for t, n, e, yaw in zip(dense_ts, north, east, ins[:, 2], strict=True)
        ]
        (self.root / "gps" / "ins.csv").write_text("\n".join(lines) + "\n")


class BoreasWriter:
    """`radar/<us>.png` with metadata columns (named by the middle azimuth), `lidar/<us>.bin`
    (N x 6), `applanix/radar_poses.csv`, `applanix/lidar_poses.csv` (UTM ENU, pyboreas' Euler
    angles) and `calib/T_radar_lidar.txt`. The simulator's scans are instantaneous, so every
    lidar point's time is 0 s from its scan; rings are not simulated and written as 0."""

    layout = "boreas"
    radar_model: RadarModel = BOREAS_RADAR_MODEL
    # Our Boreas vehicle frame is the radar's, so this is the radar's height over the road: an
    # estimate for its roof rack (the published calibration has no ground reference).
    base_height = 2.0
    altitude0 = 150.0  # the road's altitude in the pose files (Toronto is about 150 m up)
    easting0, northing0 = 625_000.0, 4_845_000.0  # UTM 17T, mid-cell of the readers' 10 km grid
    reader_offset = (5_000.0, 5_000.0)
    utm_origin = (625_000.0, 4_845_000.0)  # (easting, northing), as the Boreas reader takes it

    def __init__(self, root: Path) -> None:
        from radar2lidar.datasets.boreas import vehicle_from_lidar

        self.root = Path(root)
        self.lidar_to_vehicle = vehicle_from_lidar(cv.BOREAS_T_RADAR_LIDAR)
        self.radar_mount = Mount()
        for d in ("radar", "lidar", "applanix", "calib"):
            (self.root / d).mkdir(parents=True, exist_ok=True)

    @property
    def lidar_mount(self) -> Mount:
        return planar_mount(self.lidar_to_vehicle)

    def write_radar(self, ts_us: int, scan: np.ndarray) -> int:
        from radar2lidar.datasets.boreas import range_resolution_at

        if range_resolution_at(ts_us) != self.radar_model.range_resolution:
            raise ValueError(f"{ts_us} us is after Boreas' radar upgrade: other range bins")
        n_az = scan.shape[0]
        meta = np.zeros((n_az, 11), np.uint8)
        middle = n_az // 2 - 1  # the azimuth a Boreas scan is named after
        step = cv.NAVTECH_SWEEP_US // n_az
        az_ts = ts_us + (np.arange(n_az, dtype=np.int64) - middle) * step
        meta[:, :8] = az_ts.astype("<i8").view(np.uint8).reshape(n_az, 8)
        enc = (np.arange(n_az) * cv.BOREAS_ENCODER_SIZE // n_az).astype("<u2")
        meta[:, 8:10] = enc.view(np.uint8).reshape(n_az, 2)
        meta[:, 10] = 255
        _png(self.root / "radar" / f"{ts_us}.png", np.concatenate([meta, scan], axis=1))
        return scan.nbytes + meta.nbytes

    def write_lidar(self, ts_us: int, points_vehicle: np.ndarray) -> int:
        pts = _to_sensor(points_vehicle, self.lidar_to_vehicle)
        out = np.zeros((len(pts), 6), "<f4")  # ring and time stay 0
        out[:, :4] = pts
        _points_file(self.root / "lidar" / f"{ts_us}.bin", out)
        return out.nbytes

    def _pose_csv(
        self, name: str, times: np.ndarray, poses: np.ndarray, vehicle_from_sensor: np.ndarray
    ) -> None:
        """One applanix/<sensor>_poses.csv: the sensor's pose for each vehicle pose."""
        from radar2lidar.datasets.boreas import POSE_COLUMNS

        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        enu_vehicle = np.zeros((len(poses), 4, 4))
        enu_vehicle[:, 0, 0], enu_vehicle[:, 0, 1], enu_vehicle[:, 1, 0] = c, -s, s
        enu_vehicle[:, 1, 1], enu_vehicle[:, 2, 2], enu_vehicle[:, 3, 3] = c, 1.0, 1.0
        enu_vehicle[:, :3, 3] = np.column_stack(
            [poses[:, 0], poses[:, 1], np.full(len(poses), self.altitude0 + self.base_height)]
        )
        enu_sensor = enu_vehicle @ vehicle_from_sensor
        heading, pitch, roll = cv.boreas_euler(enu_sensor[:, :3, :3])
        t_s = np.asarray(times, np.float64) / 1e6
        grad = (lambda v: np.gradient(v, t_s)) if len(t_s) > 1 else np.zeros_like
        velocity = np.column_stack([grad(enu_sensor[:, i, 3]) for i in range(3)])
        yaw_rate = grad(np.unwrap(poses[:, 2]))
        w_sensor = enu_sensor[:, 2, :3] * yaw_rate[:, None]  # C^T (0, 0, yaw rate)
        head = POSE_COLUMNS[:4] + ("vel_east", "vel_north", "vel_up") + POSE_COLUMNS[4:]
        head += ("angvel_z", "angvel_y", "angvel_x")
        lines = [",".join(head)]
        for k, t in enumerate(times):
            e, n, u = enu_sensor[k, :3, 3] + (self.easting0, self.northing0, 0.0)
            values = [e, n, u, *velocity[k], roll[k], pitch[k], heading[k], *w_sensor[k, ::-1]]
            lines.append(f"{int(t)}," + ",".join(f"{v:.9f}" for v in values))
        (self.root / "applanix" / name).write_text("\n".join(lines) + "\n")

    def finish(
        self,
        radar_ts: np.ndarray,
        radar_poses: np.ndarray,
        lidar_ts: np.ndarray,
        dense_ts: np.ndarray,
        dense_poses: np.ndarray,
    ) -> None:
        self._pose_csv("radar_poses.csv", radar_ts, radar_poses, cv.BOREAS_RADAR_TO_OURS)
        lidar_poses = interpolate_poses(dense_ts, dense_poses, lidar_ts)
        self._pose_csv("lidar_poses.csv", lidar_ts, lidar_poses, self.lidar_to_vehicle)
        np.savetxt(self.root / "calib" / "T_radar_lidar.txt", cv.BOREAS_T_RADAR_LIDAR, fmt="%.18e")


WRITERS = {
    "mulran": MulRanWriter,
    "oxford": OxfordWriter,
    "boreas": BoreasWriter,
    "rosbag1": Rosbag1Writer,
    "rosbag2": Rosbag2Writer,
}


def _to_sensor(points_vehicle: np.ndarray, sensor_to_vehicle: np.ndarray) -> np.ndarray:
    inv = np.linalg.inv(sensor_to_vehicle)
    out = np.empty_like(points_vehicle, dtype=np.float32)
    out[:, :3] = points_vehicle[:, :3].astype(np.float64) @ inv[:3, :3].T + inv[:3, 3]
    out[:, 3] = points_vehicle[:, 3]
    return out
