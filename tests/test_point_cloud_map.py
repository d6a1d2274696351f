"""Point-cloud maps (.pcd, .ply, .las, .laz) read as occupancy maps: obstacles in, ground,
kerbs and overhead structure out, on sloping ground; the same map from every format; bad files
named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from radar2lidar.datasets.occupancy_map import load_occupancy_map
from radar2lidar.datasets.point_cloud_map import RESOLUTION_M, ground_heights, read_points
from radar2lidar.errors import DatasetError

pypcd4 = pytest.importorskip("pypcd4")
plyfile = pytest.importorskip("plyfile")
laspy = pytest.importorskip("laspy")

SLOPE = 0.08  # the ground rises 8 m per 100 m eastwards: a fixed height band would fail


def _ground(x: np.ndarray) -> np.ndarray:
    return 20.0 + SLOPE * x  # and the map's z origin is not the ground's


def scene(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(points [N, 3], xy of the two walls' points): ground, two walls, a kerb, wires above."""
    ground = rng.uniform([-60, -60], [60, 60], (60_000, 2))
    parts = [np.column_stack([ground, _ground(ground[:, 0]) + rng.normal(0, 0.03, len(ground))])]
    walls = []
    for x0, x1, y0, y1 in ((-40, 30, 10, 10.4), (20, 20.4, -50, 0)):
        wall = rng.uniform([x0, y0], [x1, y1], (8_000, 2))
        h = rng.uniform(0.2, 6.0, len(wall))
        parts.append(np.column_stack([wall, _ground(wall[:, 0]) + h]))
        walls.append(wall)
    kerb = np.column_stack([rng.uniform(-50, 50, 3000), np.full(3000, -5.0)])
    parts.append(np.column_stack([kerb, _ground(kerb[:, 0]) + 0.15]))
    wires = np.column_stack([rng.uniform(-50, 50, 3000), np.full(3000, -20.0)])
    parts.append(np.column_stack([wires, _ground(wires[:, 0]) + 7.5]))
    return np.concatenate(parts), np.concatenate(walls)


def write(points: np.ndarray, path: Path) -> Path:
    if path.suffix == ".pcd":
        pypcd4.PointCloud.from_xyz_points(points.astype(np.float32)).save(path)
    elif path.suffix == ".ply":
        v = np.zeros(len(points), dtype=[("x", "f8"), ("y", "f8"), ("z", "f8")])
        v["x"], v["y"], v["z"] = points.T
        plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex")]).write(str(path))
    else:
        header = laspy.LasHeader(point_format=3, version="1.2")
        header.scales, header.offsets = np.full(3, 0.001), points.min(axis=0)
        las = laspy.LasData(header)
        las.x, las.y, las.z = points.T
        las.write(path)
    return path


@pytest.fixture(scope="module")
def cloud() -> tuple[np.ndarray, np.ndarray]:
    return scene(np.random.default_rng(0))


def test_ground_is_read_per_tile_on_a_slope(cloud):
    points, _ = cloud
    ground = ground_heights(points[:, :2], points[:, 2])
    on_ground = np.abs(points[:, 2] - _ground(points[:, 0])) < 0.2
    assert np.percentile(np.abs(ground - _ground(points[:, 0]))[on_ground], 95) < 0.5


@pytest.mark.parametrize("suffix", [".pcd", ".ply", ".las", ".laz"])
def test_each_format_gives_the_walls_and_nothing_else(tmp_path: Path, cloud, suffix):
    points, walls = cloud
    occ = load_occupancy_map(write(points, tmp_path / f"map{suffix}"))
    assert occ.path == tmp_path / f"map{suffix}" and occ.resolution == RESOLUTION_M
    wall_cells = occ.world_to_pixel(walls)
    hit = occ.occupied[wall_cells[:, 1], wall_cells[:, 0]]
    assert hit.mean() > 0.95
    occupied_xy = occ.occupied_world_points()
    near_wall = np.min(
        [np.hypot(*(occupied_xy[:, None, :] - w[None, ::40, :]).transpose(2, 0, 1)).min(axis=1)
         for w in (walls,)], axis=0,
    )  # fmt: skip
    assert (near_wall < 1.0).mean() > 0.99  # no ground, kerb or wire cells
    reference = load_occupancy_map(write(points, tmp_path / "reference.ply"))
    # formats agree, up to points on cell edges that .las's millimetres and .pcd's float32 move
    assert (occ.occupied != reference.occupied).mean() < 1e-4


def test_bad_point_clouds_are_named(tmp_path: Path, cloud):
    garbage = tmp_path / "broken.pcd"
    garbage.write_bytes(b"not a point cloud")
    with pytest.raises(DatasetError, match="broken.pcd.*unreadable .pcd"):
        load_occupancy_map(garbage)
    with pytest.raises(DatasetError, match="missing.las.*not found"):
        load_occupancy_map(tmp_path / "missing.las")
    truncated = write(cloud[0], tmp_path / "cut.ply")
    truncated.write_bytes(truncated.read_bytes()[:5000])
    with pytest.raises(DatasetError, match="cut.ply"):
        load_occupancy_map(truncated)
    flat = np.column_stack([np.random.default_rng(1).uniform(0, 50, (500, 2)), np.zeros(500)])
    with pytest.raises(DatasetError, match="flat.pcd.*above the ground"):
        load_occupancy_map(write(flat, tmp_path / "flat.pcd"))
    with pytest.raises(DatasetError, match="not a point cloud"):
        read_points(tmp_path / "map.xyz")
