"""A 2.5-D world from a bird's-eye occupancy map: occupied regions become extruded obstacles.

Only the boundary between occupied and free cells matters to a ray, so the world is the set of
cell edges on that boundary, merged into straight runs. Each connected occupied region gets one
height (drawn from a log-normal, the map being 2-D) and one material: small regions become poles,
a share of the rest vegetation, the others buildings.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from radar2lidar.datasets.occupancy_map import OccupancyMap
from radar2lidar.simulation.world import Material, World, WorldBuilder, rectangles


def _runs(
    labels_a: np.ndarray, labels_b: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Boundary runs between two aligned label grids along axis 1.

    Returns (line index, start, stop) of maximal runs where exactly one side is occupied and the
    occupied side's label is constant.
    """
    boundary = (labels_a > 0) != (labels_b > 0)
    lab = np.where(boundary, np.maximum(labels_a, labels_b), 0)
    pad = np.pad(lab, ((0, 0), (1, 1)))
    change = pad[:, 1:] != pad[:, :-1]
    line, pos = np.nonzero(change)
    val_after = pad[line, pos + 1]
    is_start = val_after != 0
    # every run [s, e) of constant non-zero label starts at a change whose next value is non-zero
    # and stops at the next change point on the same line
    nxt_same_line = np.r_[line[1:] == line[:-1], False]
    sel = is_start & nxt_same_line
    idx = np.nonzero(sel)[0]
    starts_l, starts_p, stops_p = line[idx], pos[idx], pos[idx + 1]
    run_lab = val_after[idx]
    return starts_l, starts_p, stops_p, run_lab


def map_world(
    occ: OccupancyMap,
    seed: int,
    height_median: float = 6.0,
    height_sigma: float = 0.6,
    vegetation_share: float = 0.3,
    pole_cells: int = 6,
) -> World:
    """Obstacles from `occ`; deterministic for `seed`."""
    rng = np.random.default_rng([seed, 7400])
    labels, n = ndimage.label(occ.occupied)
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    height = np.clip(rng.lognormal(np.log(height_median), height_sigma, n + 1), 1.0, 40.0)
    material = np.where(
        rng.random(n + 1) < vegetation_share, Material.VEGETATION, Material.BUILDING
    )
    material = np.where(sizes <= pole_cells, Material.POLE, material).astype(np.int8)
    lab = np.pad(labels, 1)
    segs = []
    # Vertical cell edges (between columns c-1 and c), runs along rows.
    line, s, e, k = _runs(lab[:, :-1].T, lab[:, 1:].T)  # line: column boundary; s, e: rows
    segs.append((np.column_stack([line + 1, s]), np.column_stack([line + 1, e]), k))
    # Horizontal cell edges (between rows r-1 and r), runs along columns.
    line, s, e, k = _runs(lab[:-1, :], lab[1:, :])
    segs.append((np.column_stack([s, line + 1]), np.column_stack([e, line + 1]), k))
    a_pix = np.concatenate([x[0] for x in segs]).astype(np.float64) - 1.0  # undo the padding
    b_pix = np.concatenate([x[1] for x in segs]).astype(np.float64) - 1.0
    comp = np.concatenate([x[2] for x in segs])
    m = occ.pixel_from_world
    inv = np.linalg.inv(m[:, :2])
    a = (a_pix - m[:, 2]) @ inv.T  # pixel corner (col, row) -> world (x, y)
    b = (b_pix - m[:, 2]) @ inv.T
    return World(
        a,
        b,
        np.zeros(len(a), np.float32),
        height[comp].astype(np.float32),
        material[comp],
        comp.astype(np.int32),
    )


def world_occupancy(world: World, resolution: float = 0.25, margin_m: float = 1.0) -> OccupancyMap:
    """The occupancy map a lidar survey of `world` gives: every cell a surface crosses (people
    left out, as a map is built without them), so places can be built straight from a world's
    geometry (`map_scan_contexts`) without simulating a drive."""
    keep = world.material != Material.PERSON
    a, b = world.a[keep], world.b[keep]
    lo = np.minimum(a.min(axis=0), b.min(axis=0)) - margin_m
    hi = np.maximum(a.max(axis=0), b.max(axis=0)) + margin_m
    # half-cell steps along each segment, so no crossed cell is skipped
    steps = np.ceil(np.linalg.norm(b - a, axis=1) / (resolution / 2)).astype(np.int64) + 1
    seg = np.repeat(np.arange(len(a)), steps)
    first = np.repeat(np.cumsum(steps) - steps, steps)
    t = (np.arange(len(seg)) - first) / np.maximum(steps[seg] - 1, 1)
    points = a[seg] + t[:, None] * (b[seg] - a[seg])
    width, height = np.ceil((hi - lo) / resolution).astype(np.int64)
    col, row = np.floor((points - lo) / resolution).astype(np.int64).T
    occupied = np.zeros((height, width), bool)
    occupied[row, col] = True
    pixel_from_world = np.array(
        [[1 / resolution, 0.0, -lo[0] / resolution], [0.0, 1 / resolution, -lo[1] / resolution]]
    )
    return OccupancyMap(occupied, pixel_from_world, resolution, Path("<world>"))


PARKING_SPACING_M = 6.0  # kerb slots along a drive: a car's length and a gap
PARKING_OFFSET_M = 4.0  # from the drive's path to a parked car's centre line
CLEAR_OF_PATH_M = 3.0  # a slot this near any pose of the drive lies in a road it drives


def parked_cars(
    occ: OccupancyMap, path: np.ndarray, share: float, rng: np.random.Generator
) -> World:
    """Cars parked beside a drive through a map, which the map does not hold: a map is one
    day's survey, and a drive on another day meets that day's cars. Slots line both sides of
    `path` ([N, 2+] poses) every PARKING_SPACING_M; a `share` of those whose footprint lies in
    free map cells, clear of the drive's own path, holds a car."""
    xy = np.asarray(path, np.float64)[:, :2]
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(step)])
    s = np.arange(PARKING_SPACING_M / 2, arc[-1], PARKING_SPACING_M)
    centre = np.column_stack([np.interp(s, arc, xy[:, 0]), np.interp(s, arc, xy[:, 1])])
    seg = np.clip(np.searchsorted(arc, s) - 1, 0, len(step) - 1)
    moving = step[seg] > 0
    heading = xy[seg + 1] - xy[seg]
    centre, heading = centre[moving], heading[moving] / step[seg][moving, None]
    normal = np.column_stack([-heading[:, 1], heading[:, 0]])
    slots = np.concatenate([centre + PARKING_OFFSET_M * normal, centre - PARKING_OFFSET_M * normal])
    yaw = np.tile(np.arctan2(heading[:, 1], heading[:, 0]), 2)
    length = rng.uniform(3.8, 5.2, len(slots))
    width = rng.uniform(1.7, 2.0, len(slots))
    corners = rectangles(slots[:, 0], slots[:, 1], length, width, yaw)  # [S, 4, 2]
    footprint = np.concatenate([slots[:, None], corners], axis=1).reshape(-1, 2)
    colrow = occ.world_to_pixel(footprint)
    inside = occ.in_bounds(colrow)
    free = np.zeros(len(footprint), bool)
    free[inside] = ~occ.occupied[colrow[inside, 1], colrow[inside, 0]]
    nearest, _ = cKDTree(xy).query(slots)
    keep = free.reshape(len(slots), 5).all(axis=1) & (nearest >= CLEAR_OF_PATH_M)
    keep &= rng.random(len(slots)) < share
    wb = WorldBuilder()
    wb.polygons(corners[keep], 0.2, rng.uniform(1.4, 1.9, len(slots))[keep], Material.CAR)
    return wb.build()
