"""Stage 3: metric refinement. Radar detections are registered to the lidar occupancy map
around a candidate pose by minimising their truncated distance to the nearest occupied cell.

The distance field is SciPy's exact Euclidean distance transform of a window of the map,
sampled bilinearly. A coarse-to-fine grid search over (x, y, yaw), every pose of a level
scored at once, finds the basin; Powell's method settles the pose inside it. The same
machinery registers one scan to the previous one (odometry) through a field of its points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt, map_coordinates
from scipy.optimize import minimize

from radar2lidar.datasets.occupancy_map import OccupancyMap
from radar2lidar.geometry import wrap_angle

TRUNCATE_M = 2.0  # a detection farther than this from any occupied cell is simply unexplained
INLIER_M = 0.75  # ... and one this close is explained: the fitness is their share


@dataclass(frozen=True)
class DistanceField:
    """Distance (m) to the nearest occupied cell, truncated, on a grid with its affine."""

    metres: np.ndarray  # float32 [H, W]
    pixel_from_world: np.ndarray  # [2, 3]: [col, row] = M @ [x, y, 1]

    @classmethod
    def from_occupancy(
        cls, occupied: np.ndarray, pixel_from_world: np.ndarray, resolution: float
    ) -> DistanceField:
        if occupied.any():
            d = distance_transform_edt(~occupied) * resolution
        else:
            d = np.full(occupied.shape, TRUNCATE_M)
        return cls(np.minimum(d, TRUNCATE_M).astype(np.float32), np.asarray(pixel_from_world))

    def at(self, xy: np.ndarray) -> np.ndarray:
        """Truncated distance at world points [..., 2], bilinear (TRUNCATE_M off the window)."""
        m = self.pixel_from_world
        col = xy[..., 0] * m[0, 0] + xy[..., 1] * m[0, 1] + m[0, 2] - 0.5
        row = xy[..., 0] * m[1, 0] + xy[..., 1] * m[1, 1] + m[1, 2] - 0.5
        coords = np.stack([row.ravel(), col.ravel()])
        d = map_coordinates(self.metres, coords, order=1, mode="constant", cval=TRUNCATE_M)
        return d.reshape(xy.shape[:-1])


def map_window(occ: OccupancyMap, centre_xy: np.ndarray, radius: float) -> DistanceField:
    """The distance field of the map within `radius` metres of `centre_xy` (a square window)."""
    cx, cy = float(centre_xy[0]), float(centre_xy[1])
    corners = np.array([[cx + dx, cy + dy] for dx in (-radius, radius) for dy in (-radius, radius)])
    px = occ.world_to_pixel(corners)
    h, w = occ.shape
    c0, r0 = np.clip(px.min(axis=0), 0, [w, h])
    c1, r1 = np.clip(px.max(axis=0) + 1, 0, [w, h])
    m = occ.pixel_from_world.copy()
    m[:, 2] -= [c0, r0]
    return DistanceField.from_occupancy(occ.occupied[r0:r1, c0:c1], m, occ.resolution)


def points_field(points: np.ndarray, resolution: float = 0.25, margin: float = 10.0):
    """A distance field of a point set (a previous scan's detections), for scan-to-scan
    registration; the grid is axis-aligned in the points' own frame."""
    lo = points.min(axis=0) - margin if len(points) else np.zeros(2)
    size = np.ceil(((points.max(axis=0) + margin) - lo) / resolution).astype(int) + 1
    m = np.array([[1.0, 0.0, -lo[0]], [0.0, 1.0, -lo[1]]]) / resolution
    occupied = np.zeros((size[1], size[0]), bool)
    colrow = np.floor(points @ m[:, :2].T + m[:, 2]).astype(int)
    occupied[colrow[:, 1], colrow[:, 0]] = True
    return DistanceField.from_occupancy(occupied, m, resolution)


def _place(points: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Points [N, 2] seen from each pose [P, 3] -> world points [P, N, 2]."""
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    x = poses[:, :1] + c * points[:, 0] - s * points[:, 1]
    y = poses[:, 1:2] + s * points[:, 0] + c * points[:, 1]
    return np.stack([x, y], axis=-1)


def cost(field: DistanceField, points: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Mean truncated distance of the points from each pose [P, 3] -> [P]."""
    return field.at(_place(points, np.atleast_2d(poses))).mean(axis=1)


@dataclass(frozen=True)
class Registration:
    pose: np.ndarray  # (x, y, yaw) refined
    cost: float  # mean truncated distance (m) at the refined pose
    initial_cost: float
    fitness: float  # share of detections within INLIER_M of an occupied cell


def _grid_search(
    field: DistanceField,
    points: np.ndarray,
    centre: np.ndarray,
    step_xy: float,
    n_xy: int,
    step_yaw: float,
    n_yaw: int,
) -> np.ndarray:
    """The best pose of the (2 n_xy + 1)^2 x (2 n_yaw + 1) grid about `centre`, each scored by
    its cells' distances. The field is affine, so a translation is a fixed pixel offset: the
    points are placed once per yaw and every translation is an integer gather."""
    m = field.pixel_from_world
    o = np.arange(-n_xy, n_xy + 1) * step_xy
    shifts = np.stack(np.meshgrid(o, o, indexing="ij"), axis=-1).reshape(-1, 2)  # [T, 2]
    offset = shifts @ m[:, :2].T  # [T, 2] (col, row)
    h, w = field.metres.shape
    best = (np.inf, centre)
    for a in np.arange(-n_yaw, n_yaw + 1) * step_yaw:
        pose = centre + [0.0, 0.0, a]
        px = _place(points, pose[None])[0] @ m[:, :2].T + m[:, 2]  # [N, 2]
        c = np.floor(px[None, :, 0] + offset[:, :1]).astype(np.int64)
        r = np.floor(px[None, :, 1] + offset[:, 1:]).astype(np.int64)
        inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        d = np.where(inside, field.metres[np.clip(r, 0, h - 1), np.clip(c, 0, w - 1)], TRUNCATE_M)
        costs = d.mean(axis=1)
        t = int(np.argmin(costs))
        if costs[t] < best[0]:
            best = (float(costs[t]), pose + [shifts[t, 0], shifts[t, 1], 0.0])
    return best[1]


def register(
    field: DistanceField,
    points: np.ndarray,
    initial: np.ndarray,
    search_m: float = 4.0,
    search_deg: float = 6.0,
    max_points: int = 1500,
) -> Registration:
    """The pose near `initial` that best explains `points` (vehicle frame) in `field`."""
    initial = np.asarray(initial, np.float64)
    if len(points) == 0 or field.metres.size == 0:  # nothing seen, or a window off the map
        c0 = float(TRUNCATE_M)
        return Registration(initial, c0, c0, 0.0)
    if len(points) > max_points:  # an even thinning keeps every direction represented
        points = points[np.linspace(0, len(points) - 1, max_points).astype(int)]
    start = float(cost(field, points, initial)[0])
    best = initial
    # coarse to fine: each level searches about the last level's best pose
    for step_xy, n_xy, step_yaw, n_yaw, every in (
        (1.0, int(np.ceil(search_m)), np.deg2rad(2.0), int(np.ceil(search_deg / 2.0)), 3),
        (0.25, 3, np.deg2rad(0.5), 3, 1),
    ):
        best = _grid_search(field, points[::every], best, step_xy, n_xy, step_yaw, n_yaw)
    scale = np.array([1.0, 1.0, 0.1])  # Powell's steps in metres and tenths of radians
    res = minimize(
        lambda z: float(cost(field, points, best + z * scale)[0]),
        np.zeros(3),
        method="Powell",
        options={"xtol": 1e-2, "ftol": 1e-5, "maxfev": 200},
    )
    # the best of Powell's pose, the grid's and the start (in that order on ties): never worse
    # than where it started
    final, pose = min(
        ((float(res.fun), best + res.x * scale), (float(cost(field, points, best)[0]), best),
         (start, initial)),
        key=lambda c: c[0],
    )  # fmt: skip
    fitness = float(np.mean(field.at(_place(points, pose[None]))[0] <= INLIER_M))
    pose = np.array([pose[0], pose[1], float(wrap_angle(pose[2]))])
    return Registration(pose, final, start, fitness)
