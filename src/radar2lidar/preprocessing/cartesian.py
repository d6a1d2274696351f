"""Polar radar scans resampled onto a Cartesian bird's-eye grid, for pictures and checks."""

from __future__ import annotations

import numpy as np

from radar2lidar.datasets.base import Mount, RadarScan


def radar_to_cartesian(
    scan: RadarScan, mount: Mount = Mount(), max_range: float = 80.0, cell: float = 0.2
) -> np.ndarray:
    """Resample a polar scan onto a vehicle-frame grid: row 0 is x=+max_range (forward, top),
    column 0 is y=+max_range (left). Nearest azimuth, nearest bin; 0 outside the scan."""
    n = int(round(2 * max_range / cell))
    centres = max_range - (np.arange(n) + 0.5) * cell  # +max .. -max
    x, y = np.meshgrid(centres, centres, indexing="ij")  # rows: x, columns: y
    # vehicle -> radar frame
    dx, dy = x - mount.x, y - mount.y
    c, s = np.cos(mount.yaw), np.sin(mount.yaw)
    rx, ry = c * dx + s * dy, -s * dx + c * dy
    rng = np.hypot(rx, ry)
    bearing = np.mod(np.arctan2(ry, rx), 2 * np.pi)
    b = np.mod(scan.bearings, 2 * np.pi)
    order = np.argsort(b)
    bs = b[order]
    hi = np.searchsorted(bs, bearing) % len(bs)
    lo = (hi - 1) % len(bs)
    d_hi = np.abs(np.mod(bs[hi] - bearing + np.pi, 2 * np.pi) - np.pi)
    d_lo = np.abs(np.mod(bs[lo] - bearing + np.pi, 2 * np.pi) - np.pi)
    az = order[np.where(d_hi < d_lo, hi, lo)]
    bins = np.floor(rng / scan.range_resolution).astype(np.int64)
    inside = (bins < scan.power.shape[1]) & (rng <= max_range)
    out = np.zeros((n, n), dtype=np.float32)
    out[inside] = scan.power[az[inside], bins[inside]]
    return out


def clockwise_scan(power: np.ndarray, range_resolution: float) -> RadarScan:
    """A raw polar array [azimuths, bins] whose azimuth k lies k/n of a turn clockwise from
    forward (Navtech's order), as a RadarScan."""
    n = power.shape[0]
    return RadarScan(power, -2 * np.pi * np.arange(n) / n, range_resolution, 0)
