"""Synthetic prepared sequences for model and training tests: no dataset needed.

A few sessions drive one loop through a field of point landmarks. Lidar images are occupancy of
the landmarks in (ring, sector) polar bins around each pose (a yaw is a circular sector shift);
radar images are a blurred, noisy version of them, so the two sensors differ but agree on place.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from radar2lidar.config import RepresentationConfig
from radar2lidar.preprocessing.store import PreparedSequence, save_prepared


def polar_bins(
    poses: np.ndarray, points: np.ndarray, rings: int, sectors: int, max_range: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where each of `points` [L, 2] falls in the polar image of each of `poses` [N, 3]: frame,
    ring and sector indices [N, L] (sector 0 ahead, counter-clockwise) and whether in range."""
    d = points[None, :, :] - poses[:, None, :2]
    r = np.hypot(d[..., 0], d[..., 1])
    bearing = np.mod(np.arctan2(d[..., 1], d[..., 0]) - poses[:, None, 2], 2 * np.pi)
    ring = (r / max_range * rings).astype(np.int64)
    sector = np.minimum((bearing / (2 * np.pi) * sectors).astype(np.int64), sectors - 1)
    frame = np.broadcast_to(np.arange(len(poses))[:, None], r.shape)
    return frame, ring, sector, ring < rings


def polar_occupancy(
    poses: np.ndarray, points: np.ndarray, rings: int, sectors: int, max_range: float
) -> np.ndarray:
    """uint8 [N, rings, sectors] occupancy of `points` [L, 2] seen from `poses` [N, 3]."""
    frame, ring, sector, ok = polar_bins(poses, points, rings, sectors, max_range)
    img = np.zeros((len(poses), rings, sectors), np.uint8)
    img[frame[ok], ring[ok], sector[ok]] = 1
    return img


def synthetic_sessions(
    frames_per_session: int = 60, sessions: int = 2, seed: int = 0, spacing: float = 1.0
) -> list[PreparedSequence]:
    rng = np.random.default_rng(seed)
    cfg = RepresentationConfig()
    length = frames_per_session * spacing
    radius = length / (2 * np.pi)
    points = rng.uniform(-radius - 60, radius + 60, (900, 2))
    seqs = []
    for s in range(sessions):
        arc = (np.arange(frames_per_session) * spacing + 0.4 * s) / radius
        lateral = radius + rng.normal(0, 0.2, frames_per_session)
        x, y = lateral * np.cos(arc), lateral * np.sin(arc)
        yaw = arc + np.pi / 2 + rng.normal(0, 0.3, frames_per_session)
        poses = np.stack([x, y, yaw], 1)
        lidar = polar_occupancy(poses, points, cfg.rings, cfg.sectors, cfg.max_range)
        # Radar: sees a random 60 % of the landmarks plus clutter, blurred in azimuth, noisy.
        seen = points[rng.random(len(points)) < 0.6]
        clutter = rng.uniform(-radius - 60, radius + 60, (300, 2))
        hits = polar_occupancy(poses, np.concatenate([seen, clutter]), cfg.rings, cfg.sectors,
                               cfg.max_range).astype(np.float32)  # fmt: skip
        blurred = (hits + np.roll(hits, 1, 2) + np.roll(hits, -1, 2)) / 3
        radar = np.clip(blurred * 0.8 + rng.normal(0.05, 0.05, blurred.shape), 0, 1)
        seqs.append(
            PreparedSequence(
                name=f"synthetic-{s}",
                source="synthetic",
                timestamps=(np.arange(frames_per_session) * 250_000 + s * 10**9).astype(np.int64),
                poses=poses,
                radar_sc=(radar * 255).round().astype(np.uint8),
                lidar_sc=lidar,
                config=cfg,
            )
        )
    return seqs


def write_prepared(tmp: Path, seqs: list[PreparedSequence]) -> list[Path]:
    """Save each sequence as `tmp/<name>.npz`; returns the paths in order."""
    paths = []
    for seq in seqs:
        p = Path(tmp) / f"{seq.name}.npz"
        save_prepared(p, seq)
        paths.append(p)
    return paths


def write_prepared_sessions(tmp: Path, **kw) -> list[Path]:
    """`synthetic_sessions(**kw)` saved as prepared .npz files (not the raw synthetic dataset
    directory that `preprocessing_util.write_synthetic` writes)."""
    return write_prepared(tmp, synthetic_sessions(**kw))


def tiny_config(method: str = "joint", *extra: str):
    """A config that trains in about a second: width 4, a few small batches."""
    from radar2lidar.config import load_config

    return load_config(
        "cpu",
        overrides=[
            "model.base_channels=4",
            "training.batch_size=4",
            "training.triplets_per_epoch=8",
            "training.epochs=2",
            "training.num_threads=1",
            f"training.method={method}",
            *extra,
        ],
        environ={},
    )
