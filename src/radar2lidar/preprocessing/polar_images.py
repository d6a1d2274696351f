"""Radar and lidar scan-context images on the shared polar grid (paper Sec. 3.2).

Radar: the polar sweep is cropped to max_range and resampled onto rings x sectors by exact area
averaging (each output cell is the overlap-weighted mean of the range bins and azimuth beams it
covers), so thin returns are attenuated rather than aliased or dropped as nearest-neighbour
resizing would. Lidar: single-layer binary occupancy of the voxelised submap, a cell is 1 when it
holds at least `lidar_min_points` voxel points. `blank_rings` zeroes the innermost rings of both
images (ego-vehicle clutter), so the two sensors always see the same cells.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

from radar2lidar.config import RepresentationConfig
from radar2lidar.datasets.base import RadarScan
from radar2lidar.preprocessing.polar_grid import TWO_PI, PolarGrid


def _overlap(lo: np.ndarray, hi: np.ndarray, edges_lo: np.ndarray, edges_hi: np.ndarray):
    """Length of overlap between intervals [lo, hi) (rows) and [edges_lo, edges_hi) (columns)."""
    a = np.maximum(lo[:, None], edges_lo[None, :])
    b = np.minimum(hi[:, None], edges_hi[None, :])
    return np.clip(b - a, 0.0, None)


def _ring_means(power: np.ndarray, resolution: float, grid: PolarGrid) -> np.ndarray:
    """float32 [azimuths, rings]: exact mean of the piecewise-constant range profile per ring.

    Whole bins inside a ring are summed with one `np.add.reduceat` pass; the partial bins at the
    ring edges are added or removed by their covered fraction. Area averaging at O(bins) cost.
    """
    a, nb = power.shape
    edges = np.minimum(np.arange(grid.rings + 1) * grid.ring_width, nb * resolution)
    f = edges / resolution  # ring edges in bins
    i = np.minimum(np.floor(f).astype(np.int64), nb)
    frac = np.where(i < nb, f - i, 0.0)
    last, starts = int(i[-1]), i[:-1]
    seg = np.zeros((a, grid.rings))
    live = starts < last  # rings that start inside the scan (a non-decreasing prefix)
    if live.any():
        seg[:, live] = np.add.reduceat(power[:, :last], starts[live], axis=1, dtype=np.float64)
        seg[:, starts >= i[1:]] = 0.0  # reduceat returns an element, not 0, for empty segments
    corr = power[:, np.minimum(i, nb - 1)] * frac
    bins = np.diff(f)
    sums = seg - corr[:, :-1] + corr[:, 1:]
    return np.divide(sums, bins, out=np.zeros_like(sums), where=bins > 0).astype(np.float32)


def _azimuth_weights(bearings: np.ndarray, grid: PolarGrid) -> np.ndarray:
    """float32 [sectors, azimuths]: each beam spans its spacing, centred on its bearing."""
    phi = grid.clockwise_angle(bearings)
    if len(phi) > 1:
        step = np.abs(np.diff(np.unwrap(np.asarray(bearings, np.float64))))
        width = float(np.median(step)) if np.median(step) > 0 else TWO_PI / len(phi)
    else:
        width = TWO_PI / max(len(phi), 1)
    width = min(width, TWO_PI)
    s = np.arange(grid.sectors, dtype=np.float64)
    s_lo, s_hi = s * grid.sector_width, (s + 1) * grid.sector_width
    w = np.zeros((len(phi), grid.sectors))
    for shift in (-TWO_PI, 0.0, TWO_PI):  # beams that straddle the 0 / 2 pi seam
        w += _overlap(phi - width / 2 + shift, phi + width / 2 + shift, s_lo, s_hi)
    total = w.sum(axis=0, keepdims=True)
    return np.divide(w, total, out=np.zeros_like(w), where=total > 0).T.astype(np.float32)


_AZ_CACHE: dict[tuple[bytes, PolarGrid], sparse.csr_matrix] = {}


def _cached_azimuth_weights(bearings: np.ndarray, grid: PolarGrid) -> sparse.csr_matrix:
    """Sparse (each beam touches 2-3 sectors; a dense BLAS call this small is slower, and very
    slow on a busy machine) and cached: scans of one radar usually repeat their encoder angles."""
    key = (np.ascontiguousarray(bearings, np.float64).tobytes(), grid)
    w = _AZ_CACHE.get(key)
    if w is None:
        if len(_AZ_CACHE) > 64:
            _AZ_CACHE.clear()
        w = _AZ_CACHE[key] = sparse.csr_matrix(_azimuth_weights(bearings, grid))
    return w


def radar_scan_context(scan: RadarScan, cfg: RepresentationConfig) -> np.ndarray:
    """float32 [rings, sectors] in [0, 1]: the area-averaged polar radar image.

    With `radar_normalise='minmax'` each image is stretched to [0, 1] (after blanking), which
    removes the receiver-gain differences between radars; 'none' keeps the raw power.
    """
    grid = PolarGrid.from_config(cfg)
    power = np.asarray(scan.power, np.float32)
    if power.ndim != 2 or power.shape[0] != len(scan.bearings):
        raise ValueError(f"radar power {power.shape} does not match {len(scan.bearings)} bearings")
    n_bins = min(power.shape[1], int(np.ceil(cfg.max_range / scan.range_resolution)))
    if n_bins == 0 or len(scan.bearings) == 0:
        return np.zeros(grid.shape, np.float32)
    ring_profile = _ring_means(power[:, :n_bins], float(scan.range_resolution), grid)
    img = np.asarray(_cached_azimuth_weights(scan.bearings, grid) @ ring_profile).T.copy()
    img[: cfg.blank_rings] = 0.0
    if cfg.radar_normalise == "minmax":
        lo, hi = float(img.min()), float(img.max())
        img = (img - lo) / (hi - lo) if hi > lo else np.zeros_like(img)
    return np.clip(img, 0.0, 1.0).astype(np.float32)


def lidar_cell_counts(points: np.ndarray, cfg: RepresentationConfig) -> np.ndarray:
    """int64 [rings, sectors]: voxel points per cell of (P, 2+) points in the radar frame."""
    grid = PolarGrid.from_config(cfg)
    cell = grid.cell_index(points)
    counts = np.bincount(cell[cell >= 0], minlength=grid.rings * grid.sectors)
    return counts.reshape(grid.shape)


def lidar_scan_context(points: np.ndarray, cfg: RepresentationConfig) -> np.ndarray:
    """uint8 [rings, sectors] in {0, 1}: occupancy of the voxelised submap (radar frame)."""
    occ = (lidar_cell_counts(points, cfg) >= cfg.lidar_min_points).astype(np.uint8)
    occ[: cfg.blank_rings] = 0
    return occ


def quantise(img: np.ndarray) -> np.ndarray:
    """[0, 1] float image -> uint8 0..255, the prepared store's radar dtype."""
    return np.round(np.clip(img, 0.0, 1.0) * 255.0).astype(np.uint8)
