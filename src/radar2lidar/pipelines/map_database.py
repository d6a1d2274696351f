"""`database`: a file of lidar places built straight from a map, which `localize --database`
takes like a prepared drive (lidar images only; its radar images are blank).

It records the map it came from (its path, and a digest of its cells and frame), so a database
is refused beside another map, and the representation it was built with, which
`check_representation` compares with the model's.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from radar2lidar.config import RepresentationConfig
from radar2lidar.datasets.occupancy_map import OccupancyMap, load_occupancy_map, load_pose_file
from radar2lidar.errors import DatasetError
from radar2lidar.fingerprint import array_digest
from radar2lidar.preprocessing.map_scan_contexts import map_scan_contexts
from radar2lidar.preprocessing.store import PreparedSequence, save_prepared

SOURCE_PREFIX = "map "  # PreparedSequence.source of a database built from a map
SPACING_M = 5.0  # places sampled in free space without a route
CLEARANCE_M = 2.0  # a sampled place is at least this far from anything occupied
NEAR_M = 15.0  # ... and at most this far: a street, not an unmapped field or a block's inside


def map_digest(occ: OccupancyMap) -> str:
    """The map's cells and frame, so a database is tied to the map it was built from."""
    frame = json.dumps([occ.pixel_from_world.tolist(), occ.resolution])
    return array_digest(occ.occupied, extra=frame)


def free_space_places(occ: OccupancyMap, spacing_m: float = SPACING_M) -> np.ndarray:
    """Poses [N, 3] (yaw 0: the search is yaw-invariant) on a `spacing_m` grid over the map,
    kept where the nearest occupied cell lies between CLEARANCE_M and NEAR_M away."""
    rows, cols = np.nonzero(occ.occupied)
    if len(rows) == 0:
        raise DatasetError(occ.path, "has no occupied cells to build places from")
    cells = occ.pixel_to_world(np.column_stack([cols, rows]))
    lo, hi = cells.min(axis=0), cells.max(axis=0)
    gx, gy = (np.arange(a, b + spacing_m, spacing_m) for a, b in zip(lo, hi, strict=True))
    grid = np.column_stack([g.ravel() for g in np.meshgrid(gx, gy, indexing="ij")])
    near, _ = cKDTree(cells).query(grid, distance_upper_bound=NEAR_M)
    keep = (near >= CLEARANCE_M) & np.isfinite(near)
    return np.column_stack([grid[keep], np.zeros(int(keep.sum()))])


def build_map_database(
    map_path: Path,
    out: Path,
    cfg: RepresentationConfig,
    *,
    route: Path | None = None,
    spacing_m: float = SPACING_M,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> PreparedSequence:
    """The lidar scan context of every pose of `route` (x y yaw lines in the map's frame), or
    of places sampled in the map's free space, written atomically to `out` (.npz)."""
    from radar2lidar.pipelines.localize_database import check_route_in_map

    occ = load_occupancy_map(map_path)
    if route is not None:
        poses = load_pose_file(route)
        check_route_in_map(occ, route, poses)
    else:
        poses = free_space_places(occ, spacing_m)
        log(
            f"no --route: {len(poses)} places sampled every {spacing_m:g} m in the map's free "
            f"space, {CLEARANCE_M:g}-{NEAR_M:g} m from the nearest occupied cell"
        )
    images = np.stack(list(map_scan_contexts(occ, poses, cfg, progress)))
    db = PreparedSequence(
        name=out.stem,
        source=f"{SOURCE_PREFIX}{Path(map_path).resolve()}",  # found from any folder
        timestamps=np.arange(len(poses), dtype=np.int64),
        poses=poses,
        radar_sc=np.zeros_like(images),
        lidar_sc=images,
        config=cfg,
        source_digest=map_digest(occ),
    )
    save_prepared(out, db)
    return db


def built_from_map(db: PreparedSequence) -> bool:
    return db.source.startswith(SOURCE_PREFIX)


def check_map(path: Path, db: PreparedSequence, occ: OccupancyMap) -> None:
    """A database built from a map is refused beside any other map."""
    if built_from_map(db) and db.source_digest != map_digest(occ):
        raise DatasetError(
            path,
            f"was built from {db.source.removeprefix(SOURCE_PREFIX)}, not from {occ.path} "
            "(rebuild it with `radar2lidar database --map`)",
        )
