"""Lidar maps as point clouds (`.pcd`, `.ply`, `.las`/`.laz`, as SLAM systems write them),
turned into the bird's-eye occupancy map every `--map` takes.

A cell is occupied when at least `MIN_POINTS` points fall in it between `ABOVE_GROUND_M` above
the ground: the road, kerbs and low clutter are not obstacles, and roofs, canopies and
overhead wires above the band are not what a radar at bumper height sees. The ground is
read per `TILE_M` tile as a low percentile of its heights and interpolated between tiles, so
maps of hilly towns work and the map's own z origin does not matter. The readers are optional
extras (`pip install 'radar2lidar[maps]'`): pypcd4, plyfile and laspy (with lazrs for `.laz`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from radar2lidar.datasets.occupancy_map import OccupancyMap
from radar2lidar.errors import DatasetError

POINT_CLOUD_SUFFIXES = (".pcd", ".ply", ".las", ".laz")
RESOLUTION_M = 0.25  # as the maps `localize` accumulates from a drive's lidar
ABOVE_GROUND_M = (0.5, 4.0)  # the kept band, metres above the local ground
TILE_M = 5.0  # the ground is estimated per tile of this side
GROUND_PERCENTILE = 5.0
MIN_POINTS = 2
MAX_CELLS = 400_000_000  # as the largest occupancy image read (Image.MAX_IMAGE_PIXELS)
_READERS = {".pcd": "pypcd4", ".ply": "plyfile", ".las": "laspy", ".laz": "laspy"}


def _xyz(path: Path) -> np.ndarray:
    suffix = path.suffix.lower()
    if suffix == ".pcd":
        from pypcd4 import PointCloud

        cloud = PointCloud.from_path(path)
        return cloud.numpy(("x", "y", "z"))
    if suffix == ".ply":
        from plyfile import PlyData

        vertex = PlyData.read(str(path))["vertex"].data
        return np.column_stack([vertex["x"], vertex["y"], vertex["z"]])
    import laspy

    las = laspy.read(path)
    return np.column_stack([las.x, las.y, las.z])


def read_points(path: str | Path) -> np.ndarray:
    """float64 [N, 3] x, y, z of a point-cloud file; every defect is one error naming it."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in POINT_CLOUD_SUFFIXES:
        raise DatasetError(path, f"not a point cloud ({', '.join(POINT_CLOUD_SUFFIXES)})")
    if not path.is_file():
        raise DatasetError(path, "point-cloud map not found")
    try:
        points = np.asarray(_xyz(path), np.float64)
    except ImportError as e:
        raise DatasetError(
            path, f"reading {suffix} needs {_READERS[suffix]}: pip install 'radar2lidar[maps]'"
        ) from e
    except Exception as e:  # noqa: BLE001 - each reader raises its own kinds on a bad file
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise DatasetError(path, f"unreadable {suffix} point cloud ({first})") from e
    if points.ndim != 2 or points.shape[1] != 3:
        raise DatasetError(path, f"expected x, y, z per point, got an array of {points.shape}")
    points = points[np.isfinite(points).all(axis=1)]
    if len(points) == 0:
        raise DatasetError(path, "holds no finite points")
    return points


def ground_heights(xy: np.ndarray, z: np.ndarray, tile_m: float = TILE_M) -> np.ndarray:
    """The ground under each point [N]: each tile's GROUND_PERCENTILE-th height, interpolated
    bilinearly between tile centres, so that a slope is followed within a tile too. Tiles with
    no points take their nearest tile's ground."""
    from scipy import ndimage

    lo = xy.min(axis=0)
    cell = np.floor((xy - lo) / tile_m).astype(np.int64)
    ni, nj = (cell.max(axis=0) + 1).tolist()
    flat = cell[:, 0] * nj + cell[:, 1]
    order = np.lexsort((z, flat))  # by tile, then height
    tiles, starts, counts = np.unique(flat[order], return_index=True, return_counts=True)
    pick = starts + np.floor((counts - 1) * GROUND_PERCENTILE / 100.0).astype(np.int64)
    grid = np.full(ni * nj, np.nan)
    grid[tiles] = z[order][pick]
    grid = grid.reshape(ni, nj)
    empty = np.isnan(grid)
    if empty.any():
        nearest = ndimage.distance_transform_edt(empty, return_distances=False, return_indices=True)
        grid = grid[tuple(nearest)]
    u = (xy - lo) / tile_m - 0.5  # in tile-centre units
    i0 = np.clip(np.floor(u).astype(np.int64), 0, [ni - 1, nj - 1])
    i1 = np.minimum(i0 + 1, [ni - 1, nj - 1])
    f = np.clip(u - i0, 0.0, 1.0)
    top = grid[i0[:, 0], i0[:, 1]] * (1 - f[:, 1]) + grid[i0[:, 0], i1[:, 1]] * f[:, 1]
    bottom = grid[i1[:, 0], i0[:, 1]] * (1 - f[:, 1]) + grid[i1[:, 0], i1[:, 1]] * f[:, 1]
    return top * (1 - f[:, 0]) + bottom * f[:, 0]


def occupancy_from_points(
    points: np.ndarray,
    path: Path = Path(),
    resolution: float = RESOLUTION_M,
    band: tuple[float, float] = ABOVE_GROUND_M,
    min_points: int = MIN_POINTS,
) -> OccupancyMap:
    """The occupancy map of a point cloud [N, 3] (see the module's docstring), in the cloud's
    own x, y frame, laid out as `localize`'s accumulated maps are (x down the rows)."""
    xy, z = points[:, :2], points[:, 2]
    height = z - ground_heights(xy, z)
    keep = (height >= band[0]) & (height <= band[1])
    lo = xy.min(axis=0) - 1.0
    h, w = (np.ceil((xy.max(axis=0) + 1.0 - lo) / resolution).astype(int)).tolist()
    if h * w > MAX_CELLS:
        raise DatasetError(
            Path(path), f"spans {h * resolution:.0f} x {w * resolution:.0f} m: more than "
            f"{MAX_CELLS:,} cells of {resolution} m (crop the map to the area driven)",
        )  # fmt: skip
    m = np.array([[0.0, 1.0, -lo[1]], [1.0, 0.0, -lo[0]]]) / resolution  # [col, row]
    colrow = np.floor(xy[keep] @ m[:, :2].T + m[:, 2]).astype(np.int64)
    hits = np.bincount(colrow[:, 1] * w + colrow[:, 0], minlength=h * w)
    return OccupancyMap((hits >= min_points).reshape(h, w), m, resolution, Path(path))


def load_point_cloud_map(path: str | Path) -> OccupancyMap:
    """A point-cloud file as an occupancy map."""
    occ = occupancy_from_points(read_points(path), Path(path))
    if not occ.occupied.any():
        raise DatasetError(Path(path), f"no points {ABOVE_GROUND_M} m above the ground")
    return occ
