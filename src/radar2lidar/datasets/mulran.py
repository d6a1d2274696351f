"""MulRan reader: Navtech polar PNGs without metadata, Ouster scans, UTM global poses.

On-disk layout:
- `sensor_data/radar/polar/<ts_ns>.png`: uint8, 3360 range rows x 400 azimuth columns; column j
  is j/400 of a clockwise turn from the radar's forward axis.
- `sensor_data/Ouster/<ts_ns>.bin`: float32 N x 4 (x, y, z, intensity), interleaved.
- `global_pose.csv`: `ts_ns, r11, r12, r13, tx, r21, r22, r23, ty, r31, r32, r33, tz` (a 3 x 4
  row-major base-to-UTM matrix per row).

MulRan's base frame is already x forward, y left, z up. Nanosecond stamps become int64
microseconds (floor division), so a frame keeps its identity across readers.
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

import numpy as np

from radar2lidar.datasets import conventions as cv
from radar2lidar.datasets.base import Mount, RadarScan, Sequence
from radar2lidar.datasets.fileio import (
    check_covered,
    check_increasing,
    planar_mount,
    read_gray_png,
    read_points_bin,
    transform_cloud,
    within_pose_span,
)
from radar2lidar.errors import DatasetError
from radar2lidar.geometry import interpolate_poses

OUSTER_TO_BASE = cv.transform_matrix(cv.MULRAN_OUSTER)
RADAR_TO_BASE = cv.transform_matrix(cv.MULRAN_RADAR)


def _stamped_files(folder: Path, suffix: str) -> tuple[np.ndarray, dict[int, str]]:
    """Sorted int64 ns stamps of `<ts_ns><suffix>` files and the file name of each."""
    names = {int(p.stem): p.name for p in folder.glob(f"*{suffix}") if p.stem.isdigit()}
    return np.array(sorted(names), dtype=np.int64), names


class MulRanSequence(Sequence):
    """One MulRan drive. Index files are parsed once; scans are read on demand.

    - `utm_origin`: (easting, northing) subtracted from the UTM poses (in float64, first thing);
      default: the first pose rounded down to a `grid_m` grid, shared by every session of a place.
    """

    layout = "mulran"
    radar_mount: Mount = planar_mount(RADAR_TO_BASE)
    lidar_without_pose: int = 0

    def __init__(
        self,
        root: str | Path,
        *,
        range_resolution: float = cv.MULRAN_RANGE_RESOLUTION,
        utm_origin: tuple[float, float] | None = None,
        grid_m: float = 10_000.0,
    ):
        super().__init__(root)
        if not range_resolution > 0:
            raise ValueError(f"range_resolution must be positive, got {range_resolution}")
        self.range_resolution = float(range_resolution)
        self.utm_origin = utm_origin
        self.grid_m = grid_m
        self.radar_dir = self.root / "sensor_data" / "radar" / "polar"
        self.lidar_dir = self.root / "sensor_data" / "Ouster"
        self.pose_path = self.root / "global_pose.csv"
        if not self.radar_dir.is_dir():
            raise DatasetError(self.root, "not a MulRan folder (no sensor_data/radar/polar/)")

    # --- radar ---------------------------------------------------------------------------
    @cached_property
    def _radar_index(self) -> tuple[np.ndarray, dict[int, str]]:
        ns, names = _stamped_files(self.radar_dir, ".png")
        if len(ns) == 0:
            raise DatasetError(self.radar_dir, "no <timestamp_ns>.png radar scans found")
        return ns, names

    @cached_property
    def timestamps(self) -> np.ndarray:
        return self._radar_index[0] // 1000

    def radar_path(self, i: int) -> Path:
        ns, names = self._radar_index
        return self.radar_dir / names[int(ns[i])]

    def radar(self, i: int) -> RadarScan:
        path = self.radar_path(i)
        img = read_gray_png(path)
        bins, az = cv.MULRAN_RANGE_BINS, cv.NAVTECH_AZIMUTHS
        if img.shape != (bins, az):
            hint = ""
            if img.shape == (az, bins):
                hint = " - the polar image is rotated by 90 degrees (azimuths in rows)"
            raise DatasetError(
                path,
                f"wrong shape {img.shape[0]} x {img.shape[1]}{hint}; expected {bins} range rows "
                f"x {az} azimuth columns",
            )
        empty = np.nonzero(~img.any(axis=0))[0]
        if len(empty):
            raise DatasetError(
                path, f"{len(empty)} azimuth column(s) are all zero (first: {int(empty[0])})"
            )
        return RadarScan(
            power=np.ascontiguousarray(img.T, dtype=np.float32) / np.float32(255.0),
            bearings=-2.0 * np.pi * np.arange(az, dtype=np.float64) / az,
            range_resolution=self.range_resolution,
            timestamp=int(self.timestamps[i]),
        )

    # --- poses ---------------------------------------------------------------------------
    @cached_property
    def _timed_poses(self) -> tuple[np.ndarray, np.ndarray]:
        t_ns, mat = _read_global_pose(self.pose_path)
        if self.utm_origin is None:
            g = self.grid_m
            self.utm_origin = (
                float(np.floor(mat[0, 3] / g) * g),
                float(np.floor(mat[0, 7] / g) * g),
            )
        e0, n0 = self.utm_origin
        x = mat[:, 3] - e0  # float64 subtraction first: UTM values ~1e6 keep mm precision
        y = mat[:, 7] - n0
        yaw = np.arctan2(mat[:, 4], mat[:, 0])
        return t_ns // 1000, np.column_stack([x, y, yaw])

    @cached_property
    def poses(self) -> np.ndarray:
        times, poses = self._timed_poses
        check_covered(self.pose_path, times, self.timestamps, "radar frame(s)")
        return interpolate_poses(times, poses, self.timestamps)

    def summary(self) -> dict[str, object]:
        out = super().summary()
        out["pose_source"] = "global_pose.csv"
        out["utm_origin"] = self.utm_origin
        if self.lidar_without_pose:
            out["lidar_without_pose_frames"] = self.lidar_without_pose
        return out

    # --- lidar ---------------------------------------------------------------------------
    @cached_property
    def _lidar_index(self) -> tuple[np.ndarray, dict[int, str]]:
        """Ouster scans that global_pose.csv covers (others cannot be placed; counted in
        `lidar_without_pose`). Unfiltered when the poses are unreadable."""
        if not self.lidar_dir.is_dir():
            return np.zeros(0, dtype=np.int64), {}
        ns, names = _stamped_files(self.lidar_dir, ".bin")
        try:
            times, _ = self._timed_poses
        except DatasetError:
            return ns, names
        keep = within_pose_span(ns // 1000, times)
        self.lidar_without_pose = int((~keep).sum())
        return ns[keep], names

    @property
    def lidar_timestamps(self) -> np.ndarray:
        return self._lidar_index[0] // 1000

    @cached_property
    def lidar_poses(self) -> np.ndarray:
        times, poses = self._timed_poses
        return interpolate_poses(times, poses, self.lidar_timestamps)

    def lidar_scan(self, k: int) -> np.ndarray:
        ns, names = self._lidar_index
        if len(ns) == 0:
            raise IndexError(f"{self.root}: this sequence has no lidar")
        path = self.lidar_dir / names[int(ns[k])]
        return transform_cloud(read_points_bin(path, channel_major=False), OUSTER_TO_BASE)


def _read_global_pose(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """global_pose.csv -> (int64 ns [N], float64 [N, 12]); a header line is tolerated."""
    if not path.is_file():
        raise DatasetError(path, "pose file not found")
    lines = [ln for ln in path.read_text(encoding="utf-8", errors="replace").splitlines()]
    first = 1
    if lines and not lines[0].split(",")[0].strip().isdigit():
        lines, first = lines[1:], 2  # a header row
    stamps: list[int] = []
    rows: list[list[str]] = []
    for k, line in enumerate(lines):
        if not line.strip():
            continue
        parts = line.split(",")
        if len(parts) != 13:
            raise DatasetError(
                path, f"line {k + first}: {len(parts)} values, expected 13 (ts_ns + 3x4 matrix)"
            )
        try:
            stamps.append(int(parts[0]))
        except ValueError:
            raise DatasetError(path, f"line {k + first}: bad timestamp {parts[0]!r}") from None
        rows.append(parts[1:])
    if not rows:
        raise DatasetError(path, "no poses in file")
    try:
        mat = np.asarray(rows, dtype=np.float64)
    except ValueError as e:
        raise DatasetError(path, f"non-numeric pose value ({e})") from e
    if not np.isfinite(mat).all():
        k = int(np.argmax(~np.isfinite(mat).all(axis=1)))
        raise DatasetError(path, f"pose {k + 1}: non-finite value")
    t = np.asarray(stamps, dtype=np.int64)
    check_increasing(path, t, "timestamps", first_line=first)
    return t, mat
