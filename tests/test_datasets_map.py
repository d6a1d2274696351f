"""Occupancy maps and pose files: the real maps, the pixel convention and bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from radar2lidar.datasets.factory import open_dataset
from radar2lidar.datasets.occupancy_map import MapDataset, load_occupancy_map, load_pose_file
from radar2lidar.errors import DatasetError


def _write_map(root: Path, occupied: np.ndarray, m: list[list[float]], res: float = 0.25) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.where(occupied, 255, 0).astype(np.uint8), mode="L").save(root / "map.png")
    (root / "map.yaml").write_text(
        f"image: map.png\nresolution: {res}\npixel_from_world:\n"
        f"  - {m[0]}\n  - {m[1]}\noccupied_value: 255\n"
    )
    return root / "map.yaml"


def test_pixel_convention_and_round_trip(tmp_path: Path):
    occ = np.zeros((20, 30), bool)
    occ[3, 7] = True
    # x up the image, y to the left, 4 px per metre (as the real maps)
    y = _write_map(tmp_path, occ, [[0.0, -4.0, 15.0], [-4.0, 0.0, 10.0]])
    m = load_occupancy_map(y)
    assert m.occupied.shape == (20, 30) and m.occupied.dtype == bool
    assert m.occupied.sum() == 1 and m.resolution == 0.25
    # world (x, y) = (1.0, 0.5): col = floor(-2 + 15) = 13, row = floor(-4 + 10) = 6
    np.testing.assert_array_equal(m.world_to_pixel(np.array([[1.0, 0.5]])), [[13, 6]])
    # the one occupied cell's centre maps back onto it
    pts = m.occupied_world_points()
    assert pts.shape == (1, 2)
    np.testing.assert_array_equal(m.world_to_pixel(pts), [[7, 3]])
    np.testing.assert_allclose(pts[0], [(10 - 3.5) / 4, (15 - 7.5) / 4])
    assert m.in_bounds(np.array([[29, 19], [30, 0], [-1, 0]])).tolist() == [True, False, False]


def test_real_oxford_map_and_poses(real_maps: Path):
    ds = open_dataset(real_maps / "oxford")
    assert isinstance(ds, MapDataset)
    assert sorted(ds.pose_files) == ["seq01", "seq02", "seq07", "seq08", "seq09", "seq10"]
    p = ds.poses("seq01")
    assert p.shape == (8866, 3) and p.dtype == np.float64
    s = ds.summary()
    assert s["map_pixels"] == (8000, 8000) and s["map_size_m"] == (2000.0, 2000.0)
    assert s["sessions"]["seq01"]["frames"] == 8866
    assert 8.5 < s["sessions"]["seq01"]["length_km"] < 9.5  # "9 km" per the README
    m = ds.map
    px = m.world_to_pixel(p[:, :2])
    assert m.in_bounds(px).all()  # the drive stays on the map
    # the vehicle drives on roads: its cells are mostly free, lidar returns line the road
    assert m.occupied[px[:, 1], px[:, 0]].mean() < 0.2
    assert 0 < m.occupied.mean() < 0.1


def test_pose_file_bad_lines(tmp_path: Path):
    f = tmp_path / "poses_a.txt"
    f.write_text("# x y yaw\n0 0 0\n1 2\n")
    with pytest.raises(DatasetError, match=r"line 3: expected 3 values"):
        load_pose_file(f)
    f.write_text("0 0 0\n1 two 0\n")
    with pytest.raises(DatasetError, match=r"line 2: not a number"):
        load_pose_file(f)
    f.write_text("0 0 nan\n")
    with pytest.raises(DatasetError, match=r"line 1: non-finite"):
        load_pose_file(f)
    f.write_text("\n# nothing\n")
    with pytest.raises(DatasetError, match="no poses"):
        load_pose_file(f)
    f.write_text("0 0 0\n1.5 -2 0.1  # comment\n")
    np.testing.assert_allclose(load_pose_file(f), [[0, 0, 0], [1.5, -2, 0.1]])


def test_bad_map_yaml_and_image(tmp_path: Path):
    y = tmp_path / "map.yaml"
    y.write_text("image: map.png\nresolution: 0.25\n")
    with pytest.raises(DatasetError, match="missing key.*pixel_from_world"):
        load_occupancy_map(y)
    y.write_text("image: map.png\nresolution: 0.25\npixel_from_world: [[1, 0], [0, 1]]\n")
    with pytest.raises(DatasetError, match="2 x 3"):
        load_occupancy_map(y)
    y.write_text("image: map.png\nresolution: -1\npixel_from_world: [[1,0,0],[0,1,0]]\n")
    with pytest.raises(DatasetError, match="positive"):
        load_occupancy_map(y)
    y.write_text("image: map.png\nresolution: 0.25\npixel_from_world: [[1,0,0],[0,1,0]]\n")
    with pytest.raises(DatasetError, match="map image not found"):
        load_occupancy_map(y)
    (tmp_path / "map.png").write_bytes(b"\x89PNG\r\n\x1a\nbroken")
    with pytest.raises(DatasetError, match="unreadable or truncated") as e:
        load_occupancy_map(y)
    assert e.value.path == tmp_path / "map.png"


def test_unknown_session(tmp_path: Path):
    _write_map(tmp_path, np.zeros((4, 4), bool), [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    (tmp_path / "poses_s1.txt").write_text("0 0 0\n3 4 0\n")
    ds = MapDataset.open(tmp_path)
    assert ds.summary()["sessions"]["s1"] == {"frames": 2, "length_km": 0.005}
    with pytest.raises(DatasetError, match="no pose file for session 'x'"):
        ds.poses("x")
