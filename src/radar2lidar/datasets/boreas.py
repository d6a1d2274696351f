"""Boreas reader: Navtech polar PNGs with Oxford's metadata columns, Velodyne Alpha-Prime scans,
Applanix poses per sensor.

The format, as pyboreas (github.com/utiasASRL/pyboreas) documents and reads it (DATA_REFERENCE.md,
pyboreas/utils/radar.py `load_radar`, pyboreas/utils/utils.py `load_lidar`,
`yawPitchRollToRot`, calib/T_radar_lidar.txt):
- `radar/<ts_us>.png`: 400 azimuth rows x (11 + bins) columns; columns 0-7 the azimuth's int64
  UTC timestamp (microseconds), 8-9 its uint16 encoder count (azimuth = count * 2 pi / 5600,
  turning from x towards y of the radar frame, which is x forward, y right, z down), 10 unused
  (Oxford's valid flag), then the power bins. The file name is the timestamp of azimuth
  floor(400 / 2) - 1, the middle of the sweep. Bins are 0.0596 m before the sensor upgrade at
  1632182400 s UTC (2021-09-21) and 0.04381 m after it, decided per file by its time.
- `lidar/<ts_us>.bin`: float32 N x 6 (x, y, z, intensity, ring, time) in the lidar frame
  (z up); the name is the middle of the scan.
- `applanix/radar_poses.csv`, `applanix/lidar_poses.csv`: `GPSTime` (microseconds, the file
  name), `easting, northing, altitude` (UTM metres), velocities, `roll, pitch, heading`, angular
  velocities: the sensor's pose in an East-North-Up frame, C_enu_sensor = C1(roll) C2(pitch)
  C3(heading) (UTIAS principal rotations). Real radar rows have roll = pi (z down) and heading
  the counter-clockwise angle of the radar's forward axis from east.
- `calib/T_radar_lidar.txt`: the 4 x 4 lidar-to-radar transform (the published one is used when
  a sequence lacks it).

Conversion: our vehicle frame is the radar frame with y and z flipped (x forward, y left, z up),
origin at the radar, so `radar_mount` is the identity, radar_poses.csv gives the vehicle poses
at the radar frames, and lidar_poses.csv composed with the lidar extrinsic gives them at the
lidar scans. Yaw is the vehicle's forward axis counter-clockwise from east. Ring and per-point
time are not used.
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

import numpy as np

from radar2lidar.datasets import conventions as cv
from radar2lidar.datasets.base import RadarScan, Sequence
from radar2lidar.datasets.fileio import (
    check_covered,
    check_increasing,
    file_stamps,
    read_csv_table,
    read_navtech_scan,
    read_points_bin,
    to_float64,
    to_int64,
    transform_cloud,
    within_pose_span,
)
from radar2lidar.errors import DatasetError
from radar2lidar.geometry import interpolate_poses

POSE_COLUMNS = ("GPSTime", "easting", "northing", "altitude", "roll", "pitch", "heading")
LIDAR_FIELDS = 6


def range_resolution_at(stamp_us: int) -> float:
    """Metres per bin of a Boreas scan taken at `stamp_us`, as pyboreas decides it."""
    if stamp_us > cv.BOREAS_UPGRADE_US:
        return cv.BOREAS_RANGE_RESOLUTION_AFTER
    return cv.BOREAS_RANGE_RESOLUTION_BEFORE


def vehicle_from_lidar(radar_from_lidar: np.ndarray) -> np.ndarray:
    """4x4 lidar -> our vehicle frame, from Boreas' T_radar_lidar."""
    return cv.BOREAS_RADAR_TO_OURS @ radar_from_lidar


def _read_sensor_poses(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """applanix/<sensor>_poses.csv -> (int64 us [N], UTM easting/northing float64 [N, 2],
    C_enu_sensor [N, 3, 3])."""
    header, table = read_csv_table(path, POSE_COLUMNS)
    col = {name: table[:, header.index(name)] for name in POSE_COLUMNS}
    t = to_int64(path, col["GPSTime"], "GPSTime")
    check_increasing(path, t, "GPSTime")
    east, north, heading, pitch, roll = (
        to_float64(path, col[name], name)
        for name in ("easting", "northing", "heading", "pitch", "roll")
    )
    return t, np.column_stack([east, north]), cv.boreas_rotation(heading, pitch, roll)


def _read_transform(path: Path) -> np.ndarray:
    """A 4 x 4 rigid transform written as 4 rows of 4 numbers (calib/T_*.txt)."""
    if not path.is_file():
        raise DatasetError(path, "file not found")
    words = path.read_text(encoding="utf-8", errors="replace").split()
    if len(words) != 16:
        raise DatasetError(path, f"{len(words)} values, expected 16 (a 4 x 4 matrix)")
    try:
        m = np.array([float(w) for w in words]).reshape(4, 4)
    except ValueError as e:
        raise DatasetError(path, f"not a number ({e})") from None
    r = m[:3, :3]
    if (
        not np.isfinite(m).all()
        or np.abs(r.T @ r - np.eye(3)).max() > 1e-3
        or np.abs(m[3] - [0, 0, 0, 1]).max() > 1e-9
        or np.abs(m[:3, 3]).max() > 100
    ):
        raise DatasetError(path, "not a rigid transform (rotation, translation, last row 0 0 0 1)")
    return m


class BoreasSequence(Sequence):
    """One Boreas sequence. Index and pose files are parsed once; scans are read on demand.

    - `range_resolution`: metres per bin; None (default) picks 0.0596 or 0.04381 by each scan's
      date, as pyboreas does.
    - `utm_origin`: (easting, northing) subtracted from every position (in float64, first
      thing); default: the first radar pose rounded down to a `grid_m` grid, shared by every
      sequence of a place.
    """

    layout = "boreas"
    lidar_without_pose: int = 0

    def __init__(
        self,
        root: str | Path,
        *,
        range_resolution: float | None = None,
        utm_origin: tuple[float, float] | None = None,
        grid_m: float = 10_000.0,
    ):
        super().__init__(root)
        if range_resolution is not None and not range_resolution > 0:
            raise ValueError(f"range_resolution must be positive, got {range_resolution}")
        self.range_resolution = range_resolution
        self.utm_origin = utm_origin
        self.grid_m = grid_m
        self.radar_dir = self.root / "radar"
        self.lidar_dir = self.root / "lidar"
        self.radar_pose_path = self.root / "applanix" / "radar_poses.csv"
        self.lidar_pose_path = self.root / "applanix" / "lidar_poses.csv"
        self.calib_path = self.root / "calib" / "T_radar_lidar.txt"
        if not self.radar_dir.is_dir():
            raise DatasetError(self.root, "not a Boreas folder (no radar/ inside)")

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
        resolution = self.range_resolution or range_resolution_at(stamp)
        return read_navtech_scan(self.radar_path(i), cv.BOREAS_ENCODER_SIZE, resolution, stamp)

    # --- poses ---------------------------------------------------------------------------
    def _vehicle_poses(
        self, path: Path, vehicle_from_sensor: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(int64 us, float64 [N, 3] planar vehicle poses) from one sensor's pose file."""
        t, en, c_enu_sensor = _read_sensor_poses(path)
        if self.utm_origin is None:
            g = self.grid_m
            self.utm_origin = (float(np.floor(en[0, 0] / g) * g), float(np.floor(en[0, 1] / g) * g))
        xy = en - np.asarray(self.utm_origin)  # float64 first: UTM values ~1e6 keep mm precision
        c = c_enu_sensor @ vehicle_from_sensor[:3, :3].T  # C_enu_vehicle
        xy = xy - np.einsum("nij,j->ni", c, vehicle_from_sensor[:3, 3])[:, :2]
        return t, np.column_stack([xy, np.arctan2(c[:, 1, 0], c[:, 0, 0])])

    @cached_property
    def _radar_timed(self) -> tuple[np.ndarray, np.ndarray]:
        return self._vehicle_poses(self.radar_pose_path, cv.BOREAS_RADAR_TO_OURS)

    @cached_property
    def _lidar_timed(self) -> tuple[np.ndarray, np.ndarray]:
        if self.utm_origin is None:
            _ = self._radar_timed  # the radar poses fix the default origin
        return self._vehicle_poses(self.lidar_pose_path, self.lidar_to_vehicle)

    @cached_property
    def poses(self) -> np.ndarray:
        times, poses = self._radar_timed
        check_covered(self.radar_pose_path, times, self.timestamps, "radar frame(s)")
        return interpolate_poses(times, poses, self.timestamps)

    # --- lidar ---------------------------------------------------------------------------
    @cached_property
    def lidar_to_vehicle(self) -> np.ndarray:
        """4x4 lidar -> vehicle: the sequence's calib/T_radar_lidar.txt, else the published."""
        if self.calib_path.exists():
            return vehicle_from_lidar(_read_transform(self.calib_path))
        return vehicle_from_lidar(cv.BOREAS_T_RADAR_LIDAR)

    @cached_property
    def lidar_timestamps(self) -> np.ndarray:
        """Lidar scans that lidar_poses.csv covers (others cannot be placed; counted in
        `lidar_without_pose`). Unfiltered when the poses are unreadable."""
        if not self.lidar_dir.is_dir():
            return np.zeros(0, dtype=np.int64)
        stamps = file_stamps(self.lidar_dir, ".bin")
        if len(stamps) == 0:
            return stamps
        try:
            times, _ = self._lidar_timed
        except DatasetError:
            return stamps
        keep = within_pose_span(stamps, times)
        self.lidar_without_pose = int((~keep).sum())
        return stamps[keep]

    @cached_property
    def lidar_poses(self) -> np.ndarray:
        if len(self.lidar_timestamps) == 0:
            return np.zeros((0, 3))
        times, poses = self._lidar_timed
        return interpolate_poses(times, poses, self.lidar_timestamps)

    def lidar_scan(self, k: int) -> np.ndarray:
        stamps = self.lidar_timestamps
        if len(stamps) == 0:
            raise IndexError(f"{self.root}: this sequence has no lidar")
        path = self.lidar_dir / f"{int(stamps[k])}.bin"
        points = read_points_bin(path, channel_major=False, fields=LIDAR_FIELDS)
        return transform_cloud(points, self.lidar_to_vehicle)

    def summary(self) -> dict[str, object]:
        out = super().summary()
        out["pose_source"] = "applanix/radar_poses.csv"
        out["utm_origin"] = self.utm_origin
        out["range_resolution_m"] = self.range_resolution or range_resolution_at(
            int(self.timestamps[0])
        )
        if self.has_lidar:
            calib = self.calib_path.exists()
            out["lidar_extrinsic"] = "calib/T_radar_lidar.txt" if calib else "published default"
        if self.lidar_without_pose:
            out["lidar_without_pose_frames"] = self.lidar_without_pose
        return out
