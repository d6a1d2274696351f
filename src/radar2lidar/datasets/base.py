"""The one interface every dataset reader offers, so later stages never care where data came from.

Conventions (all readers convert to these):
- vehicle frame: x forward, y left, z up; metres;
- poses: SE(2) (x, y, yaw) of the vehicle in one metric world frame shared by every session of
  the same place; yaw counter-clockwise from +x;
- timestamps: int64 microseconds;
- radar bearings: radians, counter-clockwise from the vehicle's +x axis, in the radar's own frame
  (see `radar_mount` for where that frame sits on the vehicle). A clockwise-spinning radar
  therefore has decreasing bearings along its azimuth rows.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from radar2lidar.errors import DatasetError
from radar2lidar.geometry import path_length


@dataclass(frozen=True)
class RadarScan:
    """One polar radar sweep."""

    power: np.ndarray  # float32 [azimuths, range_bins] in [0, 1]
    bearings: np.ndarray  # float64 [azimuths], radians CCW from the radar's +x
    range_resolution: float  # metres per range bin
    timestamp: int  # microseconds: the frame's (first azimuth on Oxford, middle on Boreas)

    @property
    def max_range(self) -> float:
        return self.power.shape[1] * self.range_resolution


@dataclass(frozen=True)
class Mount:
    """Where a sensor sits in the vehicle frame (planar pose plus height)."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    yaw: float = 0.0


class Sequence(ABC):
    """One drive (session) of one dataset. Frame index i always refers to the i-th radar frame."""

    layout: str = "unknown"

    def __init__(self, root: str | Path):
        self.root = Path(root)

    @property
    def name(self) -> str:
        return self.root.name

    # --- radar --------------------------------------------------------------------------
    @property
    @abstractmethod
    def timestamps(self) -> np.ndarray:
        """int64 [N] radar frame timestamps, microseconds, increasing."""

    @property
    @abstractmethod
    def poses(self) -> np.ndarray:
        """float64 [N, 3] vehicle pose (x, y, yaw) at each radar timestamp."""

    @abstractmethod
    def radar(self, i: int) -> RadarScan:
        """Read radar frame i (lazily, from disk)."""

    radar_mount: Mount = Mount()

    # --- lidar --------------------------------------------------------------------------
    @property
    def has_lidar(self) -> bool:
        return len(self.lidar_timestamps) > 0

    @property
    def lidar_timestamps(self) -> np.ndarray:
        """int64 [K] lidar scan timestamps, microseconds (empty when there is no lidar)."""
        return np.zeros(0, dtype=np.int64)

    @property
    def lidar_poses(self) -> np.ndarray:
        """float64 [K, 3] vehicle pose at each lidar timestamp (interpolated)."""
        return np.zeros((0, 3))

    def lidar_scan(self, k: int) -> np.ndarray:
        """Lidar scan k as float32 [M, 4] (x, y, z, intensity) in the vehicle frame."""
        raise IndexError(f"{self.root}: this sequence has no lidar")

    def nearest_lidar(self, i: int) -> int:
        lt = self.lidar_timestamps
        if len(lt) == 0:
            raise IndexError(f"{self.root}: this sequence has no lidar")
        j = int(np.searchsorted(lt, self.timestamps[i]))
        j = min(max(j, 1), len(lt) - 1) if len(lt) > 1 else 0
        if len(lt) > 1 and abs(lt[j - 1] - self.timestamps[i]) <= abs(lt[j] - self.timestamps[i]):
            j -= 1
        return j

    # --- summary ------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.timestamps)

    @cached_property
    def length_m(self) -> float:
        return path_length(self.poses)

    @property
    def duration_s(self) -> float:
        t = self.timestamps
        return float(t[-1] - t[0]) / 1e6 if len(t) > 1 else 0.0

    def _summary(self, length_km: float | None) -> dict[str, object]:
        t = self.timestamps
        return {
            "layout": self.layout,
            "path": str(self.root),
            "radar_frames": len(t),
            "lidar_frames": len(self.lidar_timestamps),
            "duration_s": self.duration_s,
            "length_km": length_km,
            "start_us": int(t[0]) if len(t) else None,
            "end_us": int(t[-1]) if len(t) else None,
        }

    def summary(self) -> dict[str, object]:
        """What `radar2lidar info` prints."""
        return self._summary(self.length_m / 1000.0)

    def summary_without_poses_if_broken(self) -> dict[str, object]:
        """summary(), except that unreadable poses become `pose_problem` and no km, so `info`
        still describes a folder whose pose file is missing or broken."""
        try:
            return self.summary()
        except DatasetError as e:
            return {**self._summary(None), "pose_problem": str(e)}
