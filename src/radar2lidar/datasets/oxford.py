"""Oxford Radar RobotCar reader: Navtech polar PNGs, both Velodynes, radar odometry or INS poses.

On-disk layout (as the dataset ships it):
- `radar/<ts_us>.png`: 400 azimuth rows x (11 + bins) columns; columns 0-7 the azimuth's int64
  timestamp, 8-9 its uint16 encoder count (angle = count / 5600 of a clockwise turn), 10 a valid
  flag, then the power bins. The file name is the first azimuth's timestamp.
- `velodyne_left/<ts_us>.bin`, `velodyne_right/<ts_us>.bin`: float32 4 x N, channel-major.
- `gt/radar_odometry.csv`: relative motion between consecutive radar scans, in Oxford's vehicle
  frame (x forward, y right, z down); each row is the source (later) scan's pose in the
  destination (earlier) scan's frame, as the SDK chains them (abs_src = abs_dst @ rel).
- `gps/ins.csv`: absolute INS poses (northing, easting, down, roll, pitch, yaw; NED).

Everything is converted to our vehicle frame (x forward, y left, z up). With both Velodynes
(the default, `lidar="both"`), a lidar scan is the left Velodyne's scan merged with the right
scan nearest in time: each one alone is half-occluded by the roof, together they cover 360°.
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path
from typing import Literal

import numpy as np

from radar2lidar.datasets import conventions as cv
from radar2lidar.datasets.base import Mount, RadarScan, Sequence
from radar2lidar.datasets.fileio import (
    check_covered,
    check_increasing,
    file_stamps,
    planar_mount,
    read_csv_table,
    read_gray_png,
    read_navtech_scan,
    read_points_bin,
    to_float64,
    to_int64,
    transform_cloud,
    within_pose_span,
)
from radar2lidar.errors import DatasetError
from radar2lidar.geometry import accumulate, compose, interpolate_poses, inverse

PoseSource = Literal["auto", "ins", "odometry"]
LidarChoice = Literal["both", "left", "right", "none"]
RIGHT_MATCH_US = 50_000  # merge a right Velodyne scan only if within half a 10 Hz period


def oxford_to_ours(extrinsics: tuple[float, ...]) -> np.ndarray:
    """Oxford extrinsics (sensor in Oxford's x fwd / y right / z down frame) -> 4x4 sensor-to-
    our-vehicle transform. The sensor's own axes keep their meaning (points stay untouched)."""
    return cv.OXFORD_TO_OURS @ cv.transform_matrix(extrinsics)


VELODYNE_TO_VEHICLE = {
    "left": oxford_to_ours(cv.OXFORD_VELODYNE_LEFT),
    "right": oxford_to_ours(cv.OXFORD_VELODYNE_RIGHT),
}


def _radar_mount() -> Mount:
    # The radar frame, like the vehicle's, is x forward / y right / z down; expressing both in
    # our convention conjugates by OXFORD_TO_OURS on each side.
    m = cv.OXFORD_TO_OURS @ cv.transform_matrix(cv.OXFORD_RADAR) @ cv.OXFORD_TO_OURS
    return planar_mount(m)


def _ins_mount_ours() -> np.ndarray:
    m = cv.OXFORD_TO_OURS @ cv.transform_matrix(cv.OXFORD_INS) @ cv.OXFORD_TO_OURS
    mount = planar_mount(m)
    return np.array([mount.x, mount.y, mount.yaw])


class OxfordSequence(Sequence):
    """One Oxford Radar RobotCar drive. Index files are parsed once; scans are read on demand.

    - `range_resolution`: metres per bin; 0.0432 (SDK, default) or 0.0438 (documentation).
    - `pose_source`: "auto" prefers `gps/ins.csv` (an absolute frame every session shares) and
      falls back to `gt/radar_odometry.csv` (a frame local to this drive, origin at its first
      odometry scan).
    - `utm_origin`: (northing, easting) subtracted from INS positions; default: the first INS
      position rounded down to a `grid_m` grid, so sessions of the same place share it.
    """

    layout = "oxford"
    radar_mount: Mount = _radar_mount()
    lidar_without_pose: int = 0

    def __init__(
        self,
        root: str | Path,
        *,
        range_resolution: float = cv.OXFORD_RANGE_RESOLUTION_SDK,
        pose_source: PoseSource = "auto",
        lidar: LidarChoice = "both",
        utm_origin: tuple[float, float] | None = None,
        grid_m: float = 10_000.0,
    ):
        super().__init__(root)
        if pose_source not in ("auto", "ins", "odometry"):
            raise ValueError(f"pose_source must be auto, ins or odometry, not {pose_source!r}")
        if lidar not in ("both", "left", "right", "none"):
            raise ValueError(f"lidar must be both, left, right or none, not {lidar!r}")
        if not range_resolution > 0:
            raise ValueError(f"range_resolution must be positive, got {range_resolution}")
        self.range_resolution = float(range_resolution)
        self.pose_source_choice = pose_source
        self.lidar_choice = lidar
        self.utm_origin = utm_origin
        self.grid_m = grid_m
        self.radar_dir = self.root / "radar"
        if not self.radar_dir.is_dir():
            raise DatasetError(self.root, "not an Oxford Radar RobotCar folder (no radar/ inside)")

    # --- radar ---------------------------------------------------------------------------
    @cached_property
    def timestamps(self) -> np.ndarray:
        stamps = file_stamps(self.radar_dir, ".png")
        if len(stamps) == 0:
            raise DatasetError(self.radar_dir, "no <timestamp>.png radar scans found")
        return stamps

    def radar_path(self, i: int) -> Path:
        return self.radar_dir / f"{int(self.timestamps[i])}.png"

    def radar(self, i: int) -> RadarScan:
        stamp = int(self.timestamps[i])
        resolution = self.range_resolution
        return read_navtech_scan(self.radar_path(i), cv.OXFORD_ENCODER_SIZE, resolution, stamp)

    def azimuth_timestamps(self, i: int) -> np.ndarray:
        """int64 [400] per-azimuth timestamps of radar frame i (for motion compensation); a sweep
        whose azimuths are not stamped in strictly increasing order is refused."""
        path = self.radar_path(i)
        img = read_gray_png(path)
        if img.ndim != 2 or img.shape[1] < 8:
            raise DatasetError(path, f"wrong shape {img.shape}: no azimuth timestamp columns")
        stamps = np.ascontiguousarray(img[:, :8]).view("<i8").ravel()
        bad = np.nonzero(np.diff(stamps) <= 0)[0]
        if len(bad):
            k = int(bad[0]) + 1
            problem = (
                f"azimuth {k} is stamped {stamps[k]}, not after azimuth {k - 1}'s {stamps[k - 1]}"
            )
            raise DatasetError(path, problem)
        return stamps

    # --- poses ---------------------------------------------------------------------------
    @property
    def ins_path(self) -> Path:
        return self.root / "gps" / "ins.csv"

    @property
    def odometry_path(self) -> Path:
        return self.root / "gt" / "radar_odometry.csv"

    @cached_property
    def pose_source(self) -> str:
        """Which file the poses come from: "ins" or "odometry"."""
        choice = self.pose_source_choice
        if choice == "auto":
            if self.ins_path.is_file():
                return "ins"
            if self.odometry_path.is_file():
                return "odometry"
            raise DatasetError(
                self.root, "no poses: neither gps/ins.csv nor gt/radar_odometry.csv exists"
            )
        path = self.ins_path if choice == "ins" else self.odometry_path
        if not path.is_file():
            raise DatasetError(path, f"pose file not found (pose_source={choice!r})")
        return choice

    @cached_property
    def _timed_poses(self) -> tuple[Path, np.ndarray, np.ndarray]:
        if self.pose_source == "ins":
            return (self.ins_path, *self._read_ins())
        return (self.odometry_path, *self._read_odometry())

    def _read_odometry(self) -> tuple[np.ndarray, np.ndarray]:
        """Chain the relative motions into poses at the radar scans' own timestamps."""
        path = self.odometry_path
        cols = ("source_timestamp", "destination_timestamp", "x", "y", "yaw")
        header, table = read_csv_table(path, cols)
        # Radar odometry names the scans it relates; visual odometry only has the two columns.
        src_name, dst_name = "source_timestamp", "destination_timestamp"
        if "source_radar_timestamp" in header and "destination_radar_timestamp" in header:
            src_name, dst_name = "source_radar_timestamp", "destination_radar_timestamp"
        src = to_int64(path, table[:, header.index(src_name)], src_name)
        dst = to_int64(path, table[:, header.index(dst_name)], dst_name)
        check_increasing(path, src, src_name)
        broken = np.nonzero(dst[1:] != src[:-1])[0]
        if len(broken):
            k = int(broken[0]) + 1
            raise DatasetError(
                path,
                f"line {k + 2}: timestamps missing: {dst_name} {dst[k]} is not the previous "
                f"row's {src_name} {src[k - 1]}",
            )
        if not (src > dst).all():
            k = int(np.argmax(src <= dst))
            raise DatasetError(path, f"line {k + 2}: {src_name} is not after {dst_name}")
        x = to_float64(path, table[:, header.index("x")], "x")
        y = to_float64(path, table[:, header.index("y")], "y")
        yaw = to_float64(path, table[:, header.index("yaw")], "yaw")
        rel = np.column_stack([x, -y, -yaw])  # Oxford (y right, yaw clockwise) -> ours
        return np.concatenate([dst[:1], src]), accumulate(rel)

    def _read_ins(self) -> tuple[np.ndarray, np.ndarray]:
        """Absolute INS poses -> vehicle poses in x north / y west, shifted to a shared origin."""
        path = self.ins_path
        header, table = read_csv_table(path, ("timestamp", "northing", "easting", "yaw"))
        t = to_int64(path, table[:, header.index("timestamp")], "timestamp")
        check_increasing(path, t, "timestamp")
        north = to_float64(path, table[:, header.index("northing")], "northing")
        east = to_float64(path, table[:, header.index("easting")], "easting")
        heading = to_float64(path, table[:, header.index("yaw")], "yaw")
        if self.utm_origin is None:
            g = self.grid_m
            self.utm_origin = (float(np.floor(north[0] / g) * g), float(np.floor(east[0] / g) * g))
        n0, e0 = self.utm_origin
        ins = np.column_stack([north - n0, -(east - e0), -heading])  # float64 before anything
        return t, compose(ins, inverse(_ins_mount_ours()))

    @cached_property
    def poses(self) -> np.ndarray:
        path, times, poses = self._timed_poses
        check_covered(path, times, self.timestamps, "radar frame(s)")
        return interpolate_poses(times, poses, self.timestamps)

    # --- lidar ---------------------------------------------------------------------------
    def _lidar_stamps(self, side: str) -> np.ndarray:
        cache = self.__dict__.setdefault("_lidar_cache", {})
        if side not in cache:
            index = self.root / f"velodyne_{side}.timestamps"
            folder = self.root / f"velodyne_{side}"
            names = set(file_stamps(folder, ".bin").tolist())
            if index.is_file() and names:
                listed = _read_timestamps_file(index)
                names &= set(listed.tolist())  # listed scans that actually have a .bin
            cache[side] = np.array(sorted(names), dtype=np.int64)
        return cache[side]

    @cached_property
    def _primary_side(self) -> str | None:
        if self.lidar_choice == "none":
            return None
        if self.lidar_choice in ("left", "right"):
            return self.lidar_choice
        for side in ("left", "right"):
            if len(self._lidar_stamps(side)):
                return side
        return None

    @cached_property
    def lidar_timestamps(self) -> np.ndarray:
        """The primary Velodyne's scans that the pose file covers (others cannot be placed;
        `lidar_without_pose` counts them). Unfiltered when the poses are unreadable."""
        side = self._primary_side
        stamps = self._lidar_stamps(side) if side else np.zeros(0, dtype=np.int64)
        try:
            _, times, _ = self._timed_poses
        except DatasetError:
            return stamps
        keep = within_pose_span(stamps, times)
        self.lidar_without_pose = int((~keep).sum())
        return stamps[keep]

    @cached_property
    def lidar_poses(self) -> np.ndarray:
        _, times, poses = self._timed_poses
        return interpolate_poses(times, poses, self.lidar_timestamps)

    def _velodyne(self, side: str, stamp: int) -> np.ndarray:
        path = self.root / f"velodyne_{side}" / f"{stamp}.bin"
        return transform_cloud(read_points_bin(path, channel_major=True), VELODYNE_TO_VEHICLE[side])

    def lidar_scan(self, k: int) -> np.ndarray:
        side = self._primary_side
        if side is None:
            raise IndexError(f"{self.root}: this sequence has no lidar")
        stamp = int(self.lidar_timestamps[k])
        cloud = self._velodyne(side, stamp)
        if self.lidar_choice == "both":
            other = "right" if side == "left" else "left"
            ot = self._lidar_stamps(other)
            if len(ot):
                j = int(np.argmin(np.abs(ot - stamp)))
                if abs(int(ot[j]) - stamp) <= RIGHT_MATCH_US:
                    cloud = np.concatenate([cloud, self._velodyne(other, int(ot[j]))])
        return cloud

    def summary(self) -> dict[str, object]:
        out = super().summary()
        out["pose_source"] = self.pose_source
        if self.pose_source == "ins":
            out["utm_origin"] = self.utm_origin
        if self.lidar_choice == "both" and self.has_lidar:
            for side in ("left", "right"):
                out[f"velodyne_{side}_frames"] = len(self._lidar_stamps(side))
        if self.lidar_without_pose:
            out["lidar_without_pose_frames"] = self.lidar_without_pose
        return out


def _read_timestamps_file(path: Path) -> np.ndarray:
    """`<ts> <flag>` lines (Oxford *.timestamps) -> int64 timestamps."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError as e:
        raise DatasetError(path, f"not a text file ({e})") from e
    rows = [(k, parts[0]) for k, ln in enumerate(lines, start=1) if (parts := ln.split())]
    stamps = np.zeros(len(rows), np.int64)
    for j, (lineno, word) in enumerate(rows):
        try:
            stamps[j] = int(word)
        except (ValueError, OverflowError):
            raise DatasetError(path, f"line {lineno}: {word!r} is not a timestamp") from None
    return stamps
