"""Point detections from a polar radar sweep, the input of metric registration.

Two detectors from the radar-odometry literature: the k strongest bins of each azimuth that
stand out of their row (as in Cen and Newman's and Burnett's pipelines), or cell-averaging
CFAR, which compares each bin with the mean of its neighbours along range. Both are
vectorised over the whole sweep.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from scipy.ndimage import uniform_filter1d

from radar2lidar.datasets.base import Mount, RadarScan

Detector = Literal["k-strongest", "cfar"]
DETECTORS: tuple[str, ...] = ("k-strongest", "cfar")
MIN_RANGE_M = 2.0  # the near field holds the sensor's own leakage


def _top_k(values: np.ndarray, k: int) -> np.ndarray:
    """bool [A, B]: the `k` largest values of each row."""
    k = max(1, min(int(k), values.shape[1]))
    keep = np.zeros(values.shape, bool)
    np.put_along_axis(keep, np.argpartition(-values, k - 1, axis=1)[:, :k], True, axis=1)
    return keep


def k_strongest(power: np.ndarray, k: int, z_min: float = 2.0) -> np.ndarray:
    """bool [A, B]: the `k` strongest bins of each azimuth among those above the row's mean by
    `z_min` standard deviations."""
    floor = power.mean(axis=1, keepdims=True) + z_min * power.std(axis=1, keepdims=True)
    return _top_k(power, k) & (power > floor)


def ca_cfar(
    power: np.ndarray,
    guard: int = 2,
    train: int = 16,
    scale: float = 3.0,
    k: int = 40,
    valid: np.ndarray | None = None,
) -> np.ndarray:
    """bool [A, B]: bins above `scale` times the mean of `train` cells on each side (past
    `guard` cells) along range, local maxima only, at most the `k` strongest per azimuth
    among the `valid` range bins [B] (the noise is still estimated from every bin)."""
    p = np.asarray(power, np.float64)
    wide = uniform_filter1d(p, 2 * (guard + train) + 1, axis=1, mode="nearest")
    near = uniform_filter1d(p, 2 * guard + 1, axis=1, mode="nearest")
    n_wide, n_near = 2 * (guard + train) + 1, 2 * guard + 1
    noise = (wide * n_wide - near * n_near) / (n_wide - n_near)
    peak = (p >= np.roll(p, 1, axis=1)) & (p >= np.roll(p, -1, axis=1))
    hit = peak & (p > scale * np.maximum(noise, 1e-6))
    if valid is not None:
        hit &= valid[None, :]
    return hit & _top_k(np.where(hit, p, -1.0), k)


def detect(
    scan: RadarScan,
    mount: Mount = Mount(),
    detector: Detector = "k-strongest",
    k: int = 12,
    max_range: float = 80.0,
) -> np.ndarray:
    """Detections of one sweep as float64 [N, 2] (x, y) in the vehicle frame."""
    rng = (np.arange(scan.power.shape[1]) + 0.5) * scan.range_resolution
    inside = (rng >= MIN_RANGE_M) & (rng <= max_range)
    if detector == "k-strongest":  # only the bins inside the range band compete
        lo, hi = np.flatnonzero(inside)[[0, -1]] if inside.any() else (0, -1)
        hit = np.zeros(scan.power.shape, bool)
        hit[:, lo : hi + 1] = k_strongest(np.asarray(scan.power[:, lo : hi + 1], np.float32), k)
    elif detector == "cfar":
        hit = ca_cfar(scan.power, k=k, valid=inside)
    else:
        raise ValueError(f"unknown detector {detector!r}; choose from {DETECTORS}")
    az, b = np.nonzero(hit)
    bearing = scan.bearings[az] + mount.yaw
    r = rng[b]
    return np.column_stack([mount.x + r * np.cos(bearing), mount.y + r * np.sin(bearing)])
