"""Drives: a smooth, timed path from a route polyline or a pose file, sampled at sensor rates.

Corners are rounded by smoothing the densely resampled polyline, the car keeps to the right of
the centre line by a lane offset, slows for bends (lateral acceleration limit) and varies its
speed slowly, as a driver does; sensors then sample the path at their own rates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from radar2lidar.geometry import interpolate_poses, wrap_angle
from radar2lidar.simulation.gaussian import gaussian_filter1d

SIM_EPOCH_US = 1_600_000_000_000_000  # 2020-09-13: keeps timestamps realistic (16 digits)
DAY_US = 86_400_000_000


@dataclass
class Drive:
    """A timed path; `times_us` and `poses` are dense, sensors interpolate them."""

    times_us: np.ndarray  # int64 [M]
    poses: np.ndarray  # float64 [M, 3]
    frame_rate_hz: float | None = None  # radar rate that reproduces given poses exactly

    def sample(self, rate_hz: float, phase_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Timestamps (int64 us) and poses at `rate_hz`, from the drive's start plus `phase_s`."""
        period = int(round(1e6 / rate_hz))
        t = np.arange(self.times_us[0] + int(phase_s * 1e6), self.times_us[-1] + 1, period)
        return t.astype(np.int64), interpolate_poses(self.times_us, self.poses, t)


def resample_polyline(points: np.ndarray, step: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    q = np.arange(0.0, s[-1], step)
    return np.column_stack([np.interp(q, s, points[:, 0]), np.interp(q, s, points[:, 1])])


def route_drive(
    junction_path: np.ndarray,
    *,
    lane_offset: float,
    speed: float,
    seed: int,
    start_us: int,
    corner_radius: float = 7.0,
    max_lateral_acc: float = 2.0,
    speed_variation: float = 0.15,
) -> Drive:
    """Drive a junction polyline on the right-hand lane with a realistic speed profile."""
    rng = np.random.default_rng([seed, 7003])
    step = 0.25
    centre = resample_polyline(junction_path, step)
    centre = gaussian_filter1d(centre, corner_radius / step / 1.5, axis=0, mode="nearest")
    tangent = np.gradient(centre, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True) + 1e-12
    left = np.column_stack([-tangent[:, 1], tangent[:, 0]])
    n = len(centre)
    wander = gaussian_filter1d(rng.normal(0, 1, n), 60 / step, mode="wrap")
    wander *= 0.25 / (np.abs(wander).max() + 1e-12)
    xy = centre - left * (lane_offset + wander)[:, None]
    xy = resample_polyline(xy, step)
    d = np.gradient(xy, axis=0)
    yaw = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    curvature = np.abs(np.gradient(gaussian_filter1d(yaw, 4))) / step
    v = speed * (
        1
        + speed_variation
        * gaussian_filter1d(rng.normal(0, 1, len(xy)), 80 / step, mode="wrap")
        * 12
    )
    v = np.minimum(
        np.clip(v, 0.4 * speed, 1.6 * speed), np.sqrt(max_lateral_acc / (curvature + 1e-6))
    )
    v = np.maximum(gaussian_filter1d(v, 10 / step, mode="nearest"), 1.0)
    t = np.concatenate([[0.0], np.cumsum(step / v[:-1])])
    times = start_us + np.round(t * 1e6).astype(np.int64)
    return Drive(times, np.column_stack([xy, wrap_angle(yaw)]))


def pose_drive(poses: np.ndarray, rate_hz: float, start_us: int) -> Drive:
    """Treat given poses as radar frames at `rate_hz` (the real drive's radar rate divided by
    any stride, so the timing stays real); stationary duplicates are kept as stops."""
    period = int(round(1e6 / rate_hz))
    times = start_us + np.arange(len(poses), dtype=np.int64) * period
    return Drive(times, poses.copy(), frame_rate_hz=1e6 / period)
