"""`radar2lidar database`: lidar places straight from a map, checked against the simulator's
render of the same places, and against bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from map_world_util import hand_made_world
from typer.testing import CliRunner

from radar2lidar.cli.main import app
from radar2lidar.config import load_config
from radar2lidar.datasets.occupancy_map import OccupancyMap, load_occupancy_map
from radar2lidar.pipelines.map_drives import in_map_frame
from radar2lidar.preprocessing.map_scan_contexts import first_hits, map_scan_contexts
from radar2lidar.preprocessing.prepare import prepare_sequence
from radar2lidar.preprocessing.store import load_prepared
from radar2lidar.simulation.api import simulate

FAST = ["simulation.lidar_columns=360"]


def _grid(occupied: np.ndarray) -> OccupancyMap:
    """A map of 0.25 m cells, x up the rows and y left along the columns, as map.yaml files."""
    h, w = occupied.shape
    m = np.array([[0.0, -4.0, w / 2], [-4.0, 0.0, h / 2]])
    return OccupancyMap(occupied, m, 0.25, Path("grid"))


def _numpy_first_hits(occ: OccupancyMap, origin: np.ndarray, reach_m: float, rays: int):
    """The same march, sample by sample in numpy: the reference for the compiled kernel."""
    step = occ.resolution / 2
    t = (np.arange(int(np.ceil(reach_m / step))) + 0.5) * step
    a = np.arange(rays) * (2 * np.pi / rays)
    xy = origin + t[None, :, None] * np.stack([np.cos(a), np.sin(a)], -1)[:, None, :]
    colrow = occ.world_to_pixel(xy.reshape(-1, 2)).reshape(rays, len(t), 2)
    inside = occ.in_bounds(colrow.reshape(-1, 2)).reshape(rays, len(t))
    col, row = np.where(inside[..., None], colrow, 0).transpose(2, 0, 1)
    hit = inside & occ.occupied[row, col]
    first = hit.argmax(axis=1)
    found = hit[np.arange(rays), first]
    flat = row[np.arange(rays), first] * occ.shape[1] + col[np.arange(rays), first]
    return np.unique(flat[found])


def test_the_compiled_march_finds_the_numpy_marchs_cells():
    rng = np.random.default_rng(0)
    occ = _grid(rng.random((200, 240)) < 0.01)
    origins = rng.uniform(-20, 20, (5, 2))
    for origin, cells in zip(origins, first_hits(occ, origins, 30.0, rays=360), strict=True):
        np.testing.assert_array_equal(cells, _numpy_first_hits(occ, origin, 30.0, 360))


def test_a_wall_hides_the_wall_behind_it():
    occupied = np.zeros((400, 400), bool)
    occupied[150, 100:300] = True  # 12.5 m ahead of the origin (x up the rows)
    occupied[100, 100:300] = True  # 25 m ahead, behind the first
    (cells,) = first_hits(_grid(occupied), np.zeros((1, 2)), 40.0)
    rows = np.unique(cells // 400)
    assert rows.tolist() == [150]


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> dict[str, Path]:
    """The hand-made map, a drive along its route, and that drive's simulated lidar prepared
    in the map's frame."""
    root = tmp_path_factory.mktemp("map_db")
    map_yaml, route = hand_made_world(root)
    cfg = load_config(
        "cpu", None, [*FAST, "simulation.world=map", "simulation.layout=oxford"]
    )  # fmt: skip
    (drive,) = simulate(
        cfg.simulation, root / "drive", map_yaml=map_yaml, pose_files=[route], progress=False
    )
    prepared = prepare_sequence(drive, root / "prep", cfg.representation, progress=False)
    rendered = in_map_frame(prepared, drive.parent)
    return {"root": root, "map": map_yaml, "route": route, "drive": drive, "rendered": rendered}


def test_images_from_the_map_agree_with_the_simulated_lidar(world):
    """At the simulated drive's places, most occupied cells of the map's images are occupied in
    the simulator's render too, and the images line up at zero yaw shift."""
    sim = load_prepared(world["rendered"])
    occ = load_occupancy_map(world["map"])
    direct = np.stack(list(map_scan_contexts(occ, sim.poses, sim.config))).astype(bool)
    rendered = sim.lidar_sc.astype(bool)
    both = (direct & rendered).sum()
    assert both / direct.sum() > 0.6 and both / rendered.sum() > 0.4, (
        both / direct.sum(),
        both / rendered.sum(),
    )
    overlap = [(np.roll(direct, k, axis=2) & rendered).sum() for k in (-2, -1, 0, 1, 2)]
    assert int(np.argmax(overlap)) == 2, overlap


def _database(*args: str):
    return CliRunner().invoke(app, ["database", *args, "--no-progress"])


def _said(res) -> str:
    """The command's output unwrapped: rich folds lines at 80 columns, wherever a temporary
    folder's length puts the break."""
    return res.output.replace("\n", "")


def test_a_database_from_the_map_serves_localize_and_names_its_map(world, tmp_path: Path):
    db = tmp_path / "places.npz"
    res = _database("--map", str(world["map"]), "--route", str(world["route"]), "--out", str(db))
    assert res.exit_code == 0, res.output
    built = load_prepared(db)
    assert len(built) == len(np.loadtxt(world["route"])) and built.lidar_sc.any()
    out = tmp_path / "loc"
    loc = ["localize", str(world["drive"]), "--database", str(db), "--out", str(out)]
    res = CliRunner().invoke(app, [*loc, "--method", "scan-context", "--no-progress"])
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["map"] == str(world["map"])  # the map that built it, for refinement
    assert "offset" in summary["truth"]  # the database's poses are in the map's frame
    # a grid of walls, hard to tell places apart in: Scan Context finds 42 % of the scans
    # within 10 m here, and 56 % in the simulator's render of the route (`--map --route`)
    assert summary["stages"][0]["recall"]["10"] >= 0.35


def test_a_database_is_refused_beside_another_map(world, tmp_path: Path):
    db = tmp_path / "places.npz"
    assert _database("--map", str(world["map"]), "--out", str(db)).exit_code == 0
    other = tmp_path / "other"  # the same cells, half the resolution: another map
    other.mkdir()
    (other / "map.png").write_bytes((world["map"].parent / "map.png").read_bytes())
    text = world["map"].read_text().replace("resolution: 0.25", "resolution: 0.5")
    (other / "map.yaml").write_text(text)
    res = CliRunner().invoke(
        app,
        ["localize", str(world["drive"]), "--database", str(db), "--map", str(other / "map.yaml"),
         "--out", str(tmp_path / "loc"), "--method", "scan-context", "--no-progress"],
    )  # fmt: skip
    assert res.exit_code != 0
    assert str(db) in _said(res) and "was built from" in _said(res)


def test_without_a_route_places_are_sampled_and_said_to_be(world, tmp_path: Path):
    db = tmp_path / "sampled.npz"
    res = _database("--map", str(world["map"]), "--out", str(db), "--spacing", "10")
    assert res.exit_code == 0, res.output
    assert "sampled every 10 m" in _said(res)
    poses = load_prepared(db).poses
    assert 5 < len(poses) < 150  # a 100 m map every 10 m, less what lies on or far off walls


def test_bad_input_is_one_line_naming_it(world, tmp_path: Path):
    res = _database("--map", str(world["map"]), "--out", str(tmp_path / "db.txt"))
    assert res.exit_code != 0 and "db.txt" in _said(res)
    bad_route = tmp_path / "route.txt"
    bad_route.write_text("1 2\n")
    res = _database("--map", str(world["map"]), "--route", str(bad_route), "--out", "x.npz")
    assert res.exit_code != 0 and "route.txt" in _said(res) and "line 1" in _said(res)
