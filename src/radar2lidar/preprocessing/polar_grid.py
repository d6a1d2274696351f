"""The one polar grid that both sensors' scan contexts share (paper Sec. 3.2).

Radar and lidar images are compared cell by cell, so there is exactly one definition of a cell,
here, and both `scan_context.radar_scan_context` and `scan_context.lidar_scan_context` use it:

- ring r covers ranges [r * dr, (r + 1) * dr) with dr = max_range / rings;
- sector 0 starts at the radar's forward (+x) axis and sectors advance clockwise seen from above,
  the direction a Navtech radar spins: sector = floor(((-bearing_ccw) mod 2 pi) / (2 pi / sectors)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from radar2lidar.config import RepresentationConfig

TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class PolarGrid:
    rings: int
    sectors: int
    max_range: float

    @classmethod
    def from_config(cls, cfg: RepresentationConfig) -> PolarGrid:
        return cls(cfg.rings, cfg.sectors, cfg.max_range)

    @property
    def ring_width(self) -> float:
        return self.max_range / self.rings

    @property
    def sector_width(self) -> float:
        """Radians per sector."""
        return TWO_PI / self.sectors

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rings, self.sectors)

    def clockwise_angle(self, bearing_ccw: np.ndarray) -> np.ndarray:
        """CCW bearings -> clockwise angle from +x in [0, 2 pi)."""
        a = np.mod(-np.asarray(bearing_ccw, np.float64), TWO_PI)
        return np.where(a >= TWO_PI, 0.0, a)  # mod can round up to exactly 2 pi

    def sector_of_bearing(self, bearing_ccw: np.ndarray) -> np.ndarray:
        """int64 sector index of CCW bearings (radians)."""
        s = np.floor(self.clockwise_angle(bearing_ccw) / self.sector_width).astype(np.int64)
        return np.minimum(s, self.sectors - 1)

    def ring_of_range(self, rng: np.ndarray) -> np.ndarray:
        """int64 ring index of ranges; values >= rings mean outside the grid."""
        return np.floor(np.asarray(rng, np.float64) / self.ring_width).astype(np.int64)

    def cell_index(self, xy: np.ndarray) -> np.ndarray:
        """Flat cell index ring * sectors + sector of (P, 2+) points; -1 outside max_range."""
        xy = np.asarray(xy)
        x = xy[:, 0].astype(np.float64)
        y = xy[:, 1].astype(np.float64)
        ring = self.ring_of_range(np.hypot(x, y))
        sector = self.sector_of_bearing(np.arctan2(y, x))
        flat = ring * self.sectors + sector
        return np.where(ring < self.rings, flat, -1)

    def cell_centre_xy(self, ring: np.ndarray, sector: np.ndarray) -> np.ndarray:
        """(x, y) of the centre of cells, in the radar frame: the inverse of `cell_index`."""
        r = (np.asarray(ring, np.float64) + 0.5) * self.ring_width
        bearing = -(np.asarray(sector, np.float64) + 0.5) * self.sector_width
        return np.stack([r * np.cos(bearing), r * np.sin(bearing)], axis=-1)
