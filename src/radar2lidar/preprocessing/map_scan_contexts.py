"""Lidar scan contexts straight from a map: the paper's lidar submap taken from a global map,
with no simulator (issue 23).

A place's image holds the map's occupied cells that a lidar driving the route would have seen,
binned into the polar grid. "Seen" is a 2-D visibility: the first occupied cell along each of
`RAYS` rays cast from viewpoints `VIEWPOINT_M` apart along the route, and a place gathers the
viewpoints its submap would accumulate (Algorithm 1's window: contiguous along the route,
within `submap_max_distance` and `submap_max_yaw_deg`). Without visibility, facades behind
facades fill the image: on the Oxford map, twice the occupied cells of the simulated render,
only 35 % of them in it. A map built from lidar holds only surfaces seen from the road, so
the first hit from the road is what a drive's lidar saw of it.
"""

from __future__ import annotations

from collections.abc import Iterator

import numba
import numpy as np
from tqdm import tqdm

from radar2lidar.config import RepresentationConfig
from radar2lidar.datasets.occupancy_map import OccupancyMap
from radar2lidar.geometry import distance_along, inverse, transform_points
from radar2lidar.preprocessing.polar_images import lidar_cell_counts
from radar2lidar.preprocessing.submaps import submap_windows

RAYS = 1440  # a quarter degree: 0.35 m apart at 80 m, under the 4 m of an outer polar cell
VIEWPOINT_M = 5.0  # route distance between viewpoints (the simulated lidar's 2.5 m, halved)
# visible map cells a polar cell needs to be 1: of 1-4, the one whose images lie nearest the
# simulator's render of the same places (mean Scan Context distance) on the KAIST map's
# kaist01 route, not the Oxford map where agreement is reported (docs/benchmarks.md)
MIN_CELLS = 1


def viewpoints(poses: np.ndarray, spacing_m: float = VIEWPOINT_M) -> np.ndarray:
    """int64 indices of route poses at least `spacing_m` of driving apart (the first kept)."""
    slot = np.floor(distance_along(poses) / spacing_m).astype(np.int64)
    return np.flatnonzero(np.r_[True, slot[1:] != slot[:-1]])


@numba.njit(cache=True, nogil=True)
def _march(occupied, base, direction, step, samples):  # pragma: no cover
    """Flat index of the first occupied pixel on each ray of each origin, -1 where none:
    `base` [O, 2] the origins in pixels, `direction` [rays, 2] pixels a metre."""
    h, w = occupied.shape
    out = np.full((base.shape[0], direction.shape[0]), -1, np.int64)
    for o in range(base.shape[0]):
        for r in range(direction.shape[0]):
            for k in range(samples):
                t = (k + 0.5) * step
                col = int(np.floor(base[o, 0] + t * direction[r, 0]))
                row = int(np.floor(base[o, 1] + t * direction[r, 1]))
                if 0 <= col < w and 0 <= row < h and occupied[row, col]:
                    out[o, r] = row * w + col
                    break
    return out


def first_hits(
    occ: OccupancyMap, origins_xy: np.ndarray, reach_m: float, rays: int = RAYS
) -> list[np.ndarray]:
    """Per origin, the flat pixel indices (unique) of the first occupied cell on each ray
    within `reach_m`; cells off the map are free. Half-cell steps never step over a cell."""
    step = occ.resolution / 2.0
    angle = np.arange(rays) * (2.0 * np.pi / rays)
    m = occ.pixel_from_world
    direction = np.column_stack([np.cos(angle), np.sin(angle)]) @ m[:, :2].T
    base = np.asarray(origins_xy, np.float64).reshape(-1, 2) @ m[:, :2].T + m[:, 2]
    samples = int(np.ceil(reach_m / step))
    cells = _march(occ.occupied, base, direction, step, samples)
    return [np.unique(c[c >= 0]) for c in cells]


def map_scan_contexts(
    occ: OccupancyMap,
    poses: np.ndarray,
    cfg: RepresentationConfig,
    progress: bool = False,
) -> Iterator[np.ndarray]:
    """uint8 [R, S] lidar scan context of each pose (x, y, yaw in the map frame, the radar's
    pose), in order: the visible cells of its submap window (see the module's docstring)."""
    poses = np.asarray(poses, np.float64)
    views = viewpoints(poses)
    hits = first_hits(occ, poses[views, :2], cfg.max_range)
    order = np.arange(len(poses))
    lo, hi = submap_windows(
        order, poses, views, poses[views], cfg.submap_max_distance,
        np.deg2rad(cfg.submap_max_yaw_deg),
    )  # fmt: skip
    # every cell any viewpoint saw, once, by compact id: a place's union is then a mark and
    # a scan of one boolean per cell rather than a hash of its cells
    flat = np.concatenate([np.zeros(0, np.int64), *hits])
    cells, compact = np.unique(flat, return_inverse=True)
    w = occ.shape[1]
    cells_xy = occ.pixel_to_world(np.column_stack([cells % w, cells // w]))
    start = np.r_[0, np.cumsum([len(h) for h in hits])]
    seen = np.zeros(len(cells), bool)
    for i in tqdm(order, desc="scan contexts", disable=not progress, leave=False):
        seen[compact[start[lo[i]] : start[hi[i]]]] = True
        mine = np.flatnonzero(seen)
        seen[mine] = False
        local = transform_points(inverse(poses[i]), cells_xy[mine])
        occupied = (lidar_cell_counts(local, cfg) >= MIN_CELLS).astype(np.uint8)
        occupied[: cfg.blank_rings] = 0
        yield occupied
