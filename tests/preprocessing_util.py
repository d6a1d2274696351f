"""Small synthetic sequences for the preprocessing tests (and the prepare benchmark).

A `SyntheticSequence` drives a circle through a field of random walls. Lidar scans are the wall
points near the vehicle (plus ground points the height band must drop), radar sweeps are those
points binned into a polar image. Everything is generated from a small spec, so a directory that
holds only `synthetic.json` is a dataset any worker process can reopen (`open_synthetic`).
"""

from __future__ import annotations

import json
from functools import cached_property
from pathlib import Path

import numpy as np

from radar2lidar.datasets.base import Mount, RadarScan, Sequence
from radar2lidar.geometry import compose, wrap_angle

SPEC_NAME = "synthetic.json"
DEFAULT_SPEC = {
    "frames": 40,
    "radar_hz": 4.0,
    "lidar_hz": 10.0,
    "speed": 8.0,
    "radius": 120.0,
    "seed": 0,
    "walls": 150,
    "lidar_range": 70.0,
    "mount": [0.5, 0.1, 1.8, 0.02],
    "azimuths": 400,
    "range_bins": 480,
    "range_resolution": 0.2,
    "start_us": 1_000_000,
    "bad_radar_frames": [],
    "pose_count": None,
    "no_lidar": False,
    "wall_spacing": 0.4,
}


class SyntheticSequence(Sequence):
    layout = "synthetic"

    def __init__(self, root: str | Path, **spec: object):
        super().__init__(root)
        self.spec = {**DEFAULT_SPEC, **spec}
        m = self.spec["mount"]
        self.radar_mount = Mount(x=m[0], y=m[1], z=m[2], yaw=m[3])

    def _poses_at(self, t_us: np.ndarray) -> np.ndarray:
        s = (np.asarray(t_us, np.float64) - self.spec["start_us"]) / 1e6 * self.spec["speed"]
        a = s / self.spec["radius"]
        r = self.spec["radius"]
        return np.column_stack([r * np.sin(a), r - r * np.cos(a), wrap_angle(a)])

    @cached_property
    def timestamps(self) -> np.ndarray:
        dt = 1e6 / self.spec["radar_hz"]
        return (self.spec["start_us"] + np.arange(self.spec["frames"]) * dt).astype(np.int64)

    @property
    def poses(self) -> np.ndarray:
        p = self._poses_at(self.timestamps)
        count = self.spec["pose_count"]
        return p if count is None else p[: int(count)]

    @cached_property
    def lidar_timestamps(self) -> np.ndarray:
        if self.spec["no_lidar"]:
            return np.zeros(0, np.int64)
        t0, t1 = self.timestamps[0], self.timestamps[-1]
        dt = 1e6 / self.spec["lidar_hz"]
        return np.arange(t0 - 0.5 * dt, t1 + dt, dt).astype(np.int64)

    @cached_property
    def lidar_poses(self) -> np.ndarray:
        return self._poses_at(self.lidar_timestamps)

    @cached_property
    def world_points(self) -> np.ndarray:
        """float64 [P, 3]: wall points (x, y, z above ground) around the circle."""
        rng = np.random.default_rng(self.spec["seed"])
        r = self.spec["radius"]
        n = self.spec["walls"]
        ang = rng.uniform(0, 2 * np.pi, n)
        dist = r + rng.choice([-1, 1], n) * rng.uniform(6, 40, n)
        centre = np.column_stack([dist * np.sin(ang), r - dist * np.cos(ang)])
        length = rng.uniform(2, 15, n)
        heading = rng.uniform(0, np.pi, n)
        height = rng.uniform(1.0, 6.0, n)
        pts = []
        for c, ln, h, ht in zip(centre, length, heading, height, strict=True):
            u = np.arange(-ln / 2, ln / 2, self.spec["wall_spacing"])
            z = np.arange(0.1, ht, 0.5)
            uu, zz = np.meshgrid(u, z)
            xy = c + np.outer(uu.ravel(), [np.cos(h), np.sin(h)])
            pts.append(np.column_stack([xy, zz.ravel()]))
        return np.concatenate(pts)

    def _local(self, pose: np.ndarray, max_range: float) -> np.ndarray:
        """World points within max_range of `pose`, in that pose's frame (z unchanged)."""
        w = self.world_points
        d = w[:, :2] - pose[:2]
        near = np.einsum("ij,ij->i", d, d) <= max_range**2
        c, s = np.cos(pose[2]), np.sin(pose[2])
        d = d[near]
        return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], w[near, 2]])

    def lidar_scan(self, k: int) -> np.ndarray:
        local = self._local(self.lidar_poses[k], self.spec["lidar_range"])
        rng = np.random.default_rng(k)
        ground = np.column_stack(
            [rng.uniform(-30, 30, 2000), rng.uniform(-30, 30, 2000), np.zeros(2000)]
        )
        pts = np.concatenate([local, ground])
        return np.column_stack([pts, np.ones(len(pts))]).astype(np.float32)

    def radar(self, i: int) -> RadarScan:
        from radar2lidar.errors import DatasetError

        if i in self.spec["bad_radar_frames"]:
            raise DatasetError(self.root / f"radar/{i}.png", "truncated image")
        m = self.radar_mount
        pose = compose(self.poses[i], np.array([m.x, m.y, m.yaw]))
        local = self._local(pose, 100.0)
        a, b = self.spec["azimuths"], self.spec["range_bins"]
        bearings = -np.arange(a) * 2 * np.pi / a
        az = np.round(np.mod(-np.arctan2(local[:, 1], local[:, 0]), 2 * np.pi) / (2 * np.pi / a))
        rb = np.floor(np.hypot(local[:, 0], local[:, 1]) / self.spec["range_resolution"])
        ok = rb < b
        power = np.zeros((a, b), np.float32)
        np.add.at(power, (az[ok].astype(int) % a, rb[ok].astype(int)), 0.05)
        noise = np.random.default_rng(1000 + i).uniform(0, 0.05, (a, b)).astype(np.float32)
        return RadarScan(
            power=np.clip(power + noise, 0, 1),
            bearings=bearings,
            range_resolution=self.spec["range_resolution"],
            timestamp=int(self.timestamps[i]),
        )


def write_synthetic(root: Path, **spec: object) -> Path:
    """A dataset directory that `open_synthetic` reopens to the same sequence."""
    root.mkdir(parents=True, exist_ok=True)
    (root / SPEC_NAME).write_text(json.dumps({**DEFAULT_SPEC, **spec}))
    return root


def open_synthetic(path: Path) -> SyntheticSequence:
    return SyntheticSequence(path, **json.loads((Path(path) / SPEC_NAME).read_text()))


class PoseSequence(Sequence):
    """Only timestamps and poses (radar and lidar), for the Algorithm 1 tests."""

    def __init__(self, times, poses, lidar_times, lidar_poses, root: str = "/tmp/poses-only"):
        super().__init__(root)
        self._t, self._p = np.asarray(times, np.int64), np.asarray(poses, np.float64)
        self._lt, self._lp = np.asarray(lidar_times, np.int64), np.asarray(lidar_poses, np.float64)

    @property
    def timestamps(self) -> np.ndarray:
        return self._t

    @property
    def poses(self) -> np.ndarray:
        return self._p

    @property
    def lidar_timestamps(self) -> np.ndarray:
        return self._lt

    @property
    def lidar_poses(self) -> np.ndarray:
        return self._lp

    def radar(self, i: int) -> RadarScan:
        raise NotImplementedError


def write_mulran_scene(
    root: Path, utm=(350_000.0, 4_020_000.0), **spec: object
) -> SyntheticSequence:
    """Write a synthetic drive in the MulRan layout (radar PNGs, Ouster .bin, global_pose.csv),
    so the real reader, and its file-reading cost, sit in the loop. Returns the generator.

    Not `datasets_util.write_mulran`, which writes a few frames of noise with a straight drive
    for the reader tests; this one writes the synthetic scene, through the same format writers."""
    from datasets_util import mulran_global_pose, mulran_polar_png, ouster_bin

    from radar2lidar.datasets import conventions as cv
    from radar2lidar.datasets.mulran import OUSTER_TO_BASE, MulRanSequence

    m = MulRanSequence.radar_mount
    spec = {
        **spec,
        "mount": [m.x, m.y, m.z, m.yaw],
        "azimuths": cv.NAVTECH_AZIMUTHS,
        "range_bins": cv.MULRAN_RANGE_BINS,
        "range_resolution": cv.MULRAN_RANGE_RESOLUTION,
    }
    seq = SyntheticSequence(root, **spec)
    radar_dir = root / "sensor_data" / "radar" / "polar"
    lidar_dir = root / "sensor_data" / "Ouster"
    for i, t in enumerate(seq.timestamps):
        img = np.round(seq.radar(i).power.T * 255).astype(np.uint8)
        mulran_polar_png(radar_dir / f"{int(t) * 1000}.png", img, compress_level=1)
    to_sensor = np.linalg.inv(OUSTER_TO_BASE)
    for k, t in enumerate(seq.lidar_timestamps):
        pts = seq.lidar_scan(k).astype(np.float64)
        xyz = pts[:, :3] @ to_sensor[:3, :3].T + to_sensor[:3, 3]
        ouster_bin(lidar_dir / f"{int(t) * 1000}.bin", np.column_stack([xyz, pts[:, 3]]))
    t0, t1 = seq.lidar_timestamps[0] - 100_000, seq.lidar_timestamps[-1] + 100_000
    t = np.arange(t0, t1, 50_000)
    p = seq._poses_at(t)
    mulran_global_pose(root, t * 1000, p[:, 0] + utm[0], p[:, 1] + utm[1], p[:, 2])
    return seq
