"""A bird's-eye occupancy map accumulated from a drive's own lidar scans at their poses: the
map metric localisation registers radar against when the database is a prepared drive.

Cells are occupied where lidar returns between `above_ground` metres over the scan's ground
(its low returns nearby) and the top of the representation's height band landed on at least
`min_hits` scans, so the road, single stray returns and passing cars leave no mark. The map is
written in the `map.yaml` layout the map reader opens.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from PIL import Image
from tqdm import tqdm

from radar2lidar.datasets.base import Sequence
from radar2lidar.datasets.occupancy_map import OccupancyMap
from radar2lidar.errors import DatasetError
from radar2lidar.geometry import transform_points
from radar2lidar.io_utils import atomic_path, write_text_atomic


def accumulate_occupancy(
    seq: Sequence,
    height_band: tuple[float, float],
    resolution: float = 0.25,
    min_hits: int = 2,
    above_ground: float = 0.5,
    margin_m: float = 100.0,
    progress: bool = False,
) -> OccupancyMap:
    """Occupancy of every lidar scan of `seq` placed at its pose (x up the image rows)."""
    poses = seq.lidar_poses
    if len(poses) == 0:
        raise DatasetError(seq.root, "holds no lidar scans to build a map from")
    lo = poses[:, :2].min(axis=0) - margin_m
    hi = poses[:, :2].max(axis=0) + margin_m
    h, w = np.ceil((hi - lo) / resolution).astype(int)
    # [col, row] = [(y - lo_y) / res, (x - lo_x) / res]: x runs down the rows, y along columns
    m = np.array([[0.0, 1.0, -lo[1]], [1.0, 0.0, -lo[0]]]) / resolution
    hits = np.zeros(h * w, np.int32)
    for k in tqdm(range(len(poses)), desc="lidar map", disable=not progress, leave=False):
        pts = seq.lidar_scan(k)
        near = np.hypot(pts[:, 0], pts[:, 1]) < 30.0
        ground = np.percentile(pts[near, 2], 10) if near.any() else height_band[0]
        band = (pts[:, 2] >= ground + above_ground) & (pts[:, 2] <= height_band[1])
        xy = transform_points(poses[k], pts[band, :2])
        colrow = np.floor(xy @ m[:, :2].T + m[:, 2]).astype(np.int64)
        inside = (colrow[:, 0] >= 0) & (colrow[:, 0] < w) & (colrow[:, 1] >= 0) & (colrow[:, 1] < h)
        cells = np.unique(colrow[inside, 1] * w + colrow[inside, 0])  # one hit per scan
        hits[cells] += 1
    occupied = (hits >= min_hits).reshape(h, w)
    return OccupancyMap(occupied, pixel_from_world=m, resolution=resolution, path=Path())


def save_occupancy_map(folder: Path, occ: OccupancyMap) -> Path:
    """map.yaml and map.png in `folder`, each written atomically; returns the yaml's path."""
    folder.mkdir(parents=True, exist_ok=True)
    with atomic_path(folder / "map.png") as tmp:
        Image.fromarray(np.where(occ.occupied, 255, 0).astype(np.uint8)).save(tmp, format="PNG")
    meta = {
        "image": "map.png",
        "resolution": float(occ.resolution),
        "pixel_from_world": occ.pixel_from_world.tolist(),
        "occupied_value": 255,
    }
    write_text_atomic(folder / "map.yaml", yaml.safe_dump(meta, sort_keys=False))
    return folder / "map.yaml"
