"""Synthetic sessions for the evaluation tests: scan contexts that really depend on the place.

A world of random landmarks is seen from each pose; the lidar scan context is the occupancy of
the polar grid and the radar one a noisier, blurred, intensity version of it, so retrieval works
well within a modality and less well across, like the real thing, in milliseconds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from training_util import polar_bins, write_prepared

from radar2lidar.config import RepresentationConfig
from radar2lidar.preprocessing.store import PreparedSequence

RINGS, SECTORS, MAX_RANGE = 40, 120, 80.0


def landmarks(seed: int = 0, n: int = 3000, extent: float = 400.0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-extent, extent, size=(n, 2))


def loop_poses(
    n: int,
    radius: float = 100.0,
    laps: float = 1.0,
    phase: float = 0.0,
    jitter: float = 0.0,
    seed: int = 0,
) -> np.ndarray:
    """Poses driving a circle counter-clockwise, heading along the tangent."""
    t = phase + np.linspace(0.0, 2 * np.pi * laps, n, endpoint=False)
    rng = np.random.default_rng(seed)
    xy = radius * np.stack([np.cos(t), np.sin(t)], 1) + rng.normal(0, jitter, (n, 2))
    return np.column_stack([xy, t + np.pi / 2])


def scan_contexts(poses: np.ndarray, points: np.ndarray, radar: bool, seed: int = 0):
    """uint8 [N, R, S] polar images of `points` seen from each pose (vectorised)."""
    rng = np.random.default_rng(seed)
    frame, ring, sector, keep = polar_bins(poses, points, RINGS, SECTORS, MAX_RANGE)
    if radar:
        keep &= rng.random(keep.shape) < 0.7  # radar misses some structure
    img = np.zeros((len(poses), RINGS, SECTORS), np.float32)
    np.add.at(img, (frame[keep], ring[keep], sector[keep]), 1.0)
    if not radar:
        return (img > 0).astype(np.uint8)
    img = img + np.roll(img, 1, axis=1) * 0.5 + rng.random(img.shape) * 0.3
    return np.clip(img / img.max() * 255, 0, 255).astype(np.uint8)


def make_session(poses: np.ndarray, points: np.ndarray, name: str, seed: int = 0):
    n = len(poses)
    return PreparedSequence(
        name=name,
        source="synthetic",
        timestamps=np.arange(n, dtype=np.int64) * 250_000,
        poses=poses,
        radar_sc=scan_contexts(poses, points, True, seed),
        lidar_sc=scan_contexts(poses, points, False, seed + 1),
        config=RepresentationConfig(),
    )


def write_pair(tmp: Path, n_db: int = 80, n_q: int = 60, seed: int = 0) -> tuple[Path, Path]:
    """A database and a query session of the same loop, written as prepared .npz files."""
    pts = landmarks(seed)
    db = make_session(loop_poses(n_db, seed=seed), pts, "db", seed)
    q = make_session(loop_poses(n_q, phase=0.02, jitter=0.5, seed=seed + 7), pts, "q", seed + 3)
    db_path, q_path = write_prepared(tmp, [db, q])
    return db_path, q_path


class FakeEmbedder:
    """Stands in for inference.embedder.Embedder: rotation-invariant FFT magnitudes of the image."""

    def __init__(self, method: str = "joint", size: int = 32):
        self.method, self.size = method, size
        self.shape, self.members = (RINGS, SECTORS), 1

    def signatures(self, images: np.ndarray, modality: str) -> np.ndarray:
        spec = np.abs(np.fft.fft(np.asarray(images, np.float32), axis=2))[:, :, : self.size]
        sig = np.zeros((len(images), self.size, self.size), np.float32)
        sig[:, : min(RINGS, self.size)] = spec[:, : self.size]
        sig /= np.linalg.norm(sig.reshape(len(sig), -1), axis=1)[:, None, None] + 1e-9
        return sig.reshape(len(images), -1)

    def embeddings(self, images: np.ndarray, modality: str) -> np.ndarray:
        return np.asarray(images, np.float32)

    def embeddings_and_signatures(self, images: np.ndarray, modality: str) -> tuple:
        return self.embeddings(images, modality), self.signatures(images, modality)
