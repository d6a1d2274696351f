"""How close simulated radar is to real radar: intensity statistics and a side-by-side figure.

The statistics are the ones the issue fixes bands for (inside 80 m, intensity / 255): median,
90th and 99th percentiles and the share of bins above 0.2.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from radar2lidar.errors import DatasetError
from radar2lidar.simulation.radar import RadarSimulator
from radar2lidar.simulation.radar_model import OXFORD_RADAR_MODEL, RadarModel, calibrated
from radar2lidar.simulation.world import World
from radar2lidar.simulation.writers import OxfordWriter

OXFORD_RADAR_MOUNT = OxfordWriter.radar_mount_static()
OXFORD_RADAR_HEIGHT = OxfordWriter.base_height + OXFORD_RADAR_MOUNT.z  # above the road, metres

REAL_BANDS = {  # the real Oxford scans' figures, from the issue
    "median": (0.035, 0.055),
    "p90": (0.145, 0.17),
    "p99": (0.32, 0.345),
    "share_above_0.2": (0.05, 0.06),
}


def widened(band: tuple[float, float]) -> tuple[float, float]:
    """A band widened by half its width on both sides (the acceptance rule)."""
    lo, hi = band
    half = (hi - lo) / 2
    return lo - half, hi + half


def intensity_stats(scans: np.ndarray, range_resolution: float, max_range: float = 80.0) -> dict:
    """Statistics of uint8 polar scans [..., azimuths, bins] inside `max_range` metres."""
    bins = int(max_range / range_resolution)
    p = np.asarray(scans)[..., :bins].astype(np.float64).ravel() / 255.0
    return {
        "median": float(np.median(p)),
        "p90": float(np.percentile(p, 90)),
        "p99": float(np.percentile(p, 99)),
        "share_above_0.2": float((p > 0.2).mean()),
    }


def load_oxford_polar(path: Path) -> np.ndarray:
    """The range bins of one Oxford radar PNG, uint8 [400, bins]."""
    try:
        img = np.asarray(Image.open(path))
    except (OSError, UnidentifiedImageError) as e:
        raise DatasetError(path, f"not a readable radar image ({e})") from e
    if img.ndim != 2 or img.shape[1] <= 11:
        raise DatasetError(path, f"expected a 2-D Oxford radar image, got shape {img.shape}")
    return img[:, 11:]


def real_oxford_scans(directory: Path) -> np.ndarray:
    """All scans under `directory` (an Oxford sequence or its radar/ folder), uint8 [N, 400, B]."""
    directory = Path(directory)
    radar = directory / "radar" if (directory / "radar").is_dir() else directory
    files = sorted(radar.glob("*.png"))
    if not files:
        raise DatasetError(radar, "no radar .png scans found")
    scans = [load_oxford_polar(f) for f in files]
    width = min(s.shape[1] for s in scans)
    return np.stack([s[:, :width] for s in scans])


def sample_town_scans(
    seed: int = 0,
    n: int = 10,
    route_length: float = 2000.0,
    sub_rays: int = 5,
    radar_model: str = "calibrated",
) -> tuple[np.ndarray, float]:
    """`n` Oxford-preset radar sweeps spread along a town route (no files written).

    The town, route and first session come from `simulate`'s own job builder, so the scenes
    judged are the ones a simulation run drives through.
    """
    from dataclasses import replace

    from radar2lidar.config import SimulationConfig
    from radar2lidar.simulation.jobs import town_jobs

    cfg = SimulationConfig(
        sessions=1, seed=seed, route_length=route_length, speed=10.0, weather="clear"
    )
    job = town_jobs(cfg)[0][0]
    t, poses = job.drive.sample(4.0)
    t0 = int(job.drive.times_us[0])
    model = replace(calibrated(OXFORD_RADAR_MODEL, radar_model), sub_rays=sub_rays)
    sim = RadarSimulator(model, seed)
    mount = OXFORD_RADAR_MOUNT
    scans = []
    for k in np.linspace(0, len(poses) - 1, n).astype(int):
        x, y, yaw = poses[k]
        c, s = np.cos(yaw), np.sin(yaw)
        sx, sy = x + c * mount.x - s * mount.y, y + s * mount.x + c * mount.y
        scene = World.concat([job.world, job.actors.world_at((t[k] - t0) / 1e6)])
        scans.append(sim.sweep(scene, (sx, sy), yaw + mount.yaw, OXFORD_RADAR_HEIGHT))
    return np.stack(scans), model.range_resolution


def town_scan_sample(
    seeds: tuple[int, ...] = (0, 1, 2, 3),
    n_each: int = 8,
    sub_rays: int = 5,
    radar_model: str = "calibrated",
) -> tuple[np.ndarray, float]:
    """Sweeps pooled over several towns: single drives vary a lot (a park, an open junction),
    so the town preset is judged on a pool, as the real figures pool 11 scans."""
    parts = [
        sample_town_scans(s, n_each, sub_rays=sub_rays, radar_model=radar_model) for s in seeds
    ]
    return np.concatenate([p[0] for p in parts]), parts[0][1]


def sweeps_at_poses(world: World, poses: np.ndarray, model: RadarModel, seed: int) -> np.ndarray:
    """uint8 [N, azimuths, bins]: the Oxford radar simulated at radar poses (x, y, yaw) [N, 3],
    the simulated twins of real scans taken there."""
    sim = RadarSimulator(model, seed)
    return np.stack([sim.sweep(world, (x, y), yaw, OXFORD_RADAR_HEIGHT) for x, y, yaw in poses])


def cross_modal_measure(
    radar: np.ndarray,
    radar_xy: np.ndarray,
    lidar: np.ndarray,
    lidar_xy: np.ndarray,
    *,
    true_radius: float = 10.0,
    wrong_radius: float = 25.0,
    bright: float = 0.5,
) -> dict:
    """How much radar scan contexts look like the lidar ones, per radar scan and on average.

    radar [Q, R, S] and lidar [M, R, S] scan contexts in [0, 1] with positions [Q, 2], [M, 2]
    in one frame. Per scan: the Scan Context distance (best of all shifts) to the nearest
    lidar image within `true_radius` (its true place), the margin to the best lidar image
    beyond `wrong_radius` (positive: the true place wins), the mean and 99th percentile of the
    radar image, and the share of its bright cells (>= `bright`) that have lidar occupancy
    within one cell of the true place's image, aligned by the best shift. Scans with no lidar
    image within `true_radius` are left out.
    """
    from scipy.ndimage import maximum_filter
    from scipy.spatial.distance import cdist

    from radar2lidar.baselines.scan_context import sc_distance_matrix, sc_distance_pairs

    radar, lidar = np.asarray(radar, np.float32), np.asarray(lidar, np.float32)
    dist = sc_distance_matrix(radar, lidar)
    metres = cdist(np.asarray(radar_xy)[:, :2], np.asarray(lidar_xy)[:, :2])
    near = metres <= true_radius
    keep = near.any(axis=1) & (metres > wrong_radius).any(axis=1)
    if not keep.any():
        raise ValueError(
            f"no radar scan has lidar within {true_radius} m and beyond {wrong_radius} m"
        )
    dist, metres, near, radar = dist[keep], metres[keep], near[keep], radar[keep]
    true_idx = np.where(near, dist, np.inf).argmin(axis=1)
    true_d = dist[np.arange(len(dist)), true_idx]
    wrong_d = np.where(metres > wrong_radius, dist, np.inf).min(axis=1)
    _, shift = sc_distance_pairs(radar, lidar[true_idx])
    aligned = np.stack(
        [np.roll(li, -s, axis=-1) for li, s in zip(lidar[true_idx], shift, strict=True)]
    )
    occupied = maximum_filter(aligned > 0, size=(1, 3, 3), mode=("nearest", "nearest", "wrap"))
    lit = radar >= bright
    per_scan = {
        "true_distance": true_d,
        "margin": wrong_d - true_d,
        "mean": radar.mean(axis=(1, 2)),
        "p99": np.percentile(radar.reshape(len(radar), -1), 99, axis=1),
        "bright_near_lidar": (lit & occupied).sum(axis=(1, 2))
        / np.maximum(lit.sum(axis=(1, 2)), 1),
    }
    return {
        "scans": int(keep.sum()),
        "mean": {k: float(v.mean()) if len(v) else float("nan") for k, v in per_scan.items()},
        "per_scan": {k: v.tolist() for k, v in per_scan.items()},
        "true_index": true_idx.tolist(),
    }
