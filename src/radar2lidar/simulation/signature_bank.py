"""Synthetic signature banks of any size, for retrieval benchmarks at map scale.

Shaped like the real ones: `signature_size`^2 non-negative FFT magnitudes whose mean and
spread fall off with spatial frequency (as `model.signature` crops them, DC in the centre), on
a low-dimensional manifold (a fixed random mixing of `latent` place factors), and with
neighbours along trajectories: each drive's place factors follow a stationary AR(1) process
in distance, so signatures decorrelate over `correlation_m`. A query is another sensor's view
of a database place: the same place factors, its own observation noise. Drives are distinct
places (no revisits), so each query has one true stretch of road.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from radar2lidar.io_utils import atomic_path


@dataclasses.dataclass(frozen=True)
class SyntheticBank:
    """The settings of a synthetic bank; with `seed`, they fix every value."""

    places: int
    signature_size: int = 32
    drive_places: int = 4000  # places per drive
    spacing_m: float = 1.0  # along-track distance between places
    correlation_m: float = 10.0  # distance over which place factors decorrelate to 1/e
    latent: int = 64  # place factors per signature
    place_noise: float = 0.3  # per-place detail off the manifold, relative
    query_noise: float = 2.0  # the query sensor's own noise, relative
    seed: int = 0

    @property
    def dim(self) -> int:
        return self.signature_size**2

    def drive_and_step(self, place: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.divmod(np.asarray(place), self.drive_places)


def _frequency_profile(size: int) -> np.ndarray:
    """Per-value scale, falling as 1/(1 + f/4) with the distance f from the crop's DC centre."""
    f = np.hypot(*np.meshgrid(np.arange(size) - size // 2, np.arange(size) - size // 2))
    return (1.0 / (1.0 + f / 4.0)).ravel().astype(np.float32)


def _place_factors(spec: SyntheticBank, drives: int, rng: np.random.Generator) -> np.ndarray:
    """[drives, drive_places, latent] unit-variance AR(1) factors along each drive."""
    from scipy.signal import lfilter

    a = float(np.exp(-spec.spacing_m / spec.correlation_m))
    e = rng.standard_normal((drives, spec.drive_places, spec.latent), dtype=np.float32)
    e[:, 0] /= np.sqrt(1 - a * a)  # start in the stationary distribution
    return lfilter([np.sqrt(1 - a * a)], [1.0, -a], e, axis=1).astype(np.float32)


def _observe(z: np.ndarray, mix: np.ndarray, profile: np.ndarray, noise: float, rng) -> np.ndarray:
    """Signatures [P, D] of place factors [P, latent] seen with relative `noise`."""
    x = z @ mix
    x += noise * profile * rng.standard_normal(x.shape, dtype=np.float32)
    x += 2.0 * profile  # FFT magnitudes sit on a mean spectrum
    return np.abs(x, out=x)


def write_synthetic_bank(
    path: Path, spec: SyntheticBank, queries: int, drives_per_chunk: int = 8
) -> tuple[np.ndarray, np.ndarray]:
    """Write `spec.places` signatures to the .npy `path` (atomically, a chunk of drives at a
    time, never all in memory); return (`queries` query signatures [Q, D], their places [Q])."""
    rng = np.random.default_rng(spec.seed)
    profile = _frequency_profile(spec.signature_size)
    mix = rng.standard_normal((spec.latent, spec.dim), dtype=np.float32)
    mix *= profile / np.sqrt(spec.latent)
    query_places = np.sort(rng.choice(spec.places, size=min(queries, spec.places), replace=False))
    query_sigs = np.empty((len(query_places), spec.dim), np.float32)
    drives = -(-spec.places // spec.drive_places)
    with atomic_path(path) as tmp:
        out = np.lib.format.open_memmap(tmp, "w+", np.float32, (spec.places, spec.dim))
        for d0 in range(0, drives, drives_per_chunk):
            z = _place_factors(spec, min(drives_per_chunk, drives - d0), rng)
            z = z.reshape(-1, spec.latent)
            lo = d0 * spec.drive_places
            z = z[: spec.places - lo]
            out[lo : lo + len(z)] = _observe(z, mix, profile, spec.place_noise, rng)
            here = (query_places >= lo) & (query_places < lo + len(z))
            zq = z[query_places[here] - lo]
            query_sigs[here] = _observe(zq, mix, profile, spec.query_noise, rng)
        out.flush()
        del out
    return query_sigs, query_places
