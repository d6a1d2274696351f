"""Simulated drives read back through the real readers: frames, poses and sensor agreement."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image
from scipy.spatial import cKDTree

from radar2lidar.config import load_config
from radar2lidar.datasets.factory import open_sequence
from radar2lidar.simulation.api import simulate
from radar2lidar.simulation.writers import WRITERS


def tiny_cfg(layout: str, sessions: int = 2, **extra):
    sets = [
        f"simulation.layout={layout}",
        f"simulation.sessions={sessions}",
        "simulation.route_length=100",
        "simulation.max_frames=4",
        "simulation.lidar_columns=900",
    ]
    sets += [f"simulation.{k}={v}" for k, v in extra.items()]
    return load_config("cpu", overrides=sets).simulation


@pytest.fixture(scope="module", params=["mulran", "oxford", "boreas"])
def drive(request, tmp_path_factory) -> tuple[str, Path, list[Path]]:
    out = tmp_path_factory.mktemp(f"sim_{request.param}")
    return request.param, out, simulate(tiny_cfg(request.param), out, progress=False)


def test_layout_files(drive):
    layout, out, paths = drive
    assert [p.name for p in paths] == ["session_00", "session_01"]
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no partial folders left
    world = json.loads((out / "world.json").read_text())
    assert world["layout"] == layout and len(world["sessions"]) == 2
    s = paths[0]
    if layout == "mulran":
        png = sorted((s / "sensor_data" / "radar" / "polar").glob("*.png"))[0]
        img = np.asarray(Image.open(png))
        assert img.shape == (3360, 400) and img.dtype == np.uint8
        assert len(png.stem) == 19  # nanoseconds
        assert (s / "global_pose.csv").read_text().split(",")[4].startswith("35")  # UTM-like
    elif layout == "boreas":
        png = sorted((s / "radar").glob("*.png"))[0]
        img = np.asarray(Image.open(png))
        assert img.shape == (400, 11 + 3360)  # 0.0596 m bins before the 2021 upgrade
        stamps = np.ascontiguousarray(img[:, :8]).view("<i8").ravel()
        assert stamps[199] == int(png.stem) and (np.diff(stamps) > 0).all()  # mid-sweep name
        head = (s / "applanix" / "radar_poses.csv").read_text().splitlines()[0]
        assert head.startswith("GPSTime,easting,northing,altitude,vel_east,vel_north,vel_up,")
        lidar = sorted((s / "lidar").glob("*.bin"))[0]
        assert lidar.stat().st_size % 24 == 0 and (s / "applanix" / "lidar_poses.csv").is_file()
    else:
        png = sorted((s / "radar").glob("*.png"))[0]
        img = np.asarray(Image.open(png))
        assert img.shape == (400, 11 + 3768)
        enc = np.ascontiguousarray(img[:, 8:10]).view("<u2").ravel()
        np.testing.assert_array_equal(enc, np.arange(400) * 14)
        stamps = np.ascontiguousarray(img[:, :8]).view("<i8").ravel()
        assert stamps[0] == int(png.stem) and (np.diff(stamps) > 0).all()
        head = (s / "gt" / "radar_odometry.csv").read_text().splitlines()[0]
        real = "source_timestamp,destination_timestamp,x,y,z,roll,pitch,yaw,"
        assert head.startswith(real) and (s / "gps" / "ins.csv").is_file()


def test_reader_recovers_ground_truth_poses(drive):
    layout, _, paths = drive
    writer = WRITERS[layout]
    for p in paths:
        seq = open_sequence(p, utm_origin=writer.utm_origin)
        gt = np.loadtxt(p / "ground_truth_radar_poses.txt")
        np.testing.assert_array_equal(seq.timestamps, gt[:, 0].astype(np.int64))
        np.testing.assert_allclose(seq.poses[:, :2], gt[:, 1:3], atol=1e-3)
        dyaw = (seq.poses[:, 2] - gt[:, 3] + np.pi) % (2 * np.pi) - np.pi
        assert np.abs(dyaw).max() < 1e-3
        assert seq.has_lidar and len(seq.lidar_timestamps) >= len(seq)
        # with the readers' default origin the frame is shifted by the documented offset
        default = open_sequence(p)
        np.testing.assert_allclose(
            default.poses[:, :2] - seq.poses[:, :2],
            np.broadcast_to(writer.reader_offset, seq.poses[:, :2].shape),
            atol=1e-3,
        )


def test_sessions_share_the_world_frame(drive):
    layout, _, paths = drive
    a, b = (open_sequence(p, utm_origin=WRITERS[layout].utm_origin) for p in paths)
    assert np.linalg.norm(a.poses[0, :2] - b.poses[0, :2]) < 3.0  # same start, other lane
    assert a.timestamps[0] != b.timestamps[0]  # another day


def test_radar_strong_returns_lie_on_lidar_surfaces(drive):
    layout, _, paths = drive
    seq = open_sequence(paths[0], utm_origin=WRITERS[layout].utm_origin)
    base = WRITERS[layout].base_height
    i = 2
    scan, cloud = seq.radar(i), seq.lidar_scan(seq.nearest_lidar(i))
    assert scan.power.shape[0] == 400
    walls = cloud[(cloud[:, 2] > 0.5 - base) & (cloud[:, 2] < 3.0 - base)]
    ground = cloud[np.abs(cloud[:, 2] + base) < 0.1]
    assert len(ground) > 0.2 * len(cloud)  # the lidar frame's ground sits at -base_height
    strong = scan.power > 85 / 255  # strong echoes only
    near = int(60 / scan.range_resolution)
    strong[strong[:, :near].sum(axis=1) > 300] = False  # saturation streaks fill whole rows
    j, b = np.nonzero(strong)
    r = (b + 0.5) * scan.range_resolution
    keep = r < 60
    m = seq.radar_mount
    tree = cKDTree(walls[:, :2])

    def distances(bearings: np.ndarray) -> np.ndarray:
        x, y = r[keep] * np.cos(bearings), r[keep] * np.sin(bearings)
        c, s = np.cos(m.yaw), np.sin(m.yaw)
        return tree.query(np.column_stack([m.x + c * x - s * y, m.y + s * x + c * y]))[0]

    assert keep.sum() > 30
    good = distances(scan.bearings[j[keep]])
    mirrored = distances(-scan.bearings[j[keep]])  # a wrong spin direction would look like this
    assert np.median(good) < 0.35
    assert np.median(mirrored) > 3 * np.median(good)


def test_deterministic_for_a_seed(tmp_path):
    cfg = tiny_cfg("mulran", sessions=1, max_frames=2)
    a = simulate(cfg, tmp_path / "a", progress=False)[0]
    b = simulate(cfg, tmp_path / "b", progress=False)[0]
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    c = simulate(
        tiny_cfg("mulran", sessions=1, max_frames=2, seed=1), tmp_path / "c", progress=False
    )[0]
    assert (c / "global_pose.csv").read_bytes() != (a / "global_pose.csv").read_bytes()


def test_interrupted_session_leaves_nothing_complete(tmp_path, monkeypatch):
    import radar2lidar.simulation.session_run as session_run

    calls = {"n": 0}
    real = session_run.simulate_lidar

    def failing(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] > 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(session_run, "simulate_lidar", failing)
    with pytest.raises(KeyboardInterrupt):
        # in this process (so the patch applies), not with the lidar in a second one
        simulate(tiny_cfg("mulran", sessions=1), tmp_path, progress=False, workers=1)
    assert list(tmp_path.iterdir()) == []


def test_resume_keeps_finished_sessions_with_the_same_settings(tmp_path):
    cfg = tiny_cfg("mulran", sessions=2, max_frames=2)
    first = simulate(cfg, tmp_path, progress=False)
    stamp = (first[0] / "session.json").stat().st_mtime_ns
    pose_bytes = (first[1] / "global_pose.csv").read_bytes()
    shutil.rmtree(first[1])  # as if the run had been interrupted during session 1
    again = simulate(cfg, tmp_path, progress=False)
    assert again == first
    assert (first[0] / "session.json").stat().st_mtime_ns == stamp  # kept, not redone
    assert (first[1] / "global_pose.csv").read_bytes() == pose_bytes  # redone identically
    world = json.loads((tmp_path / "world.json").read_text())
    assert [s["radar_frames"] for s in world["sessions"]] == [2, 2]
    # one more session: the first two are kept
    assert (
        len(simulate(tiny_cfg("mulran", sessions=3, max_frames=2), tmp_path, progress=False)) == 3
    )
    assert (first[0] / "session.json").stat().st_mtime_ns == stamp
    # other settings: every session is simulated again
    simulate(tiny_cfg("mulran", sessions=2, max_frames=3), tmp_path, progress=False)
    assert (first[0] / "session.json").stat().st_mtime_ns != stamp
    assert len(open_sequence(first[0], utm_origin=WRITERS["mulran"].utm_origin)) == 3


def test_radar_model_is_part_of_a_sessions_settings(tmp_path):
    """Switching radar models simulates the sessions again; an original-model session records
    no model, so sessions simulated before the setting existed are still kept."""
    cfg = tiny_cfg("mulran", sessions=1, radar_model="original")
    original = simulate(cfg, tmp_path, progress=False)[0]
    record = json.loads((original / "session.json").read_text())
    assert "radar_model" not in record["config"]
    stamp = (original / "session.json").stat().st_mtime_ns
    simulate(cfg, tmp_path, progress=False)
    assert (original / "session.json").stat().st_mtime_ns == stamp  # kept
    first_scan = min((original / "sensor_data").rglob("*.png"))
    old_bytes = first_scan.read_bytes()
    simulate(tiny_cfg("mulran", sessions=1), tmp_path, progress=False)  # calibrated, the default
    record = json.loads((original / "session.json").read_text())
    assert record["config"]["radar_model"] == "calibrated"
    assert first_scan.read_bytes() != old_bytes


def test_town_kind_is_part_of_a_sessions_settings(tmp_path):
    """A grid town's session records no kind, so sessions simulated before kinds existed are
    kept; another kind is another world, simulated again."""
    grid = simulate(tiny_cfg("mulran", sessions=1), tmp_path, progress=False)[0]
    assert "town_kind" not in json.loads((grid / "session.json").read_text())["config"]
    poses = (grid / "global_pose.csv").read_bytes()
    simulate(tiny_cfg("mulran", sessions=1, town_kind="old_town"), tmp_path, progress=False)
    record = json.loads((grid / "session.json").read_text())
    assert record["config"]["town_kind"] == "old_town"
    assert (grid / "global_pose.csv").read_bytes() != poses  # another town, another route


def test_map_world_with_pose_files(tmp_path):
    occ = np.zeros((200, 200), np.uint8)
    occ[40:60, 20:180] = 255  # a long building left of the path (x up the image, y left)
    occ[150:152, 90:92] = 255  # a pole
    Image.fromarray(occ).save(tmp_path / "map.png")
    meta = {
        "image": "map.png",
        "resolution": 0.25,
        "occupied_value": 255,
        "pixel_from_world": [[0.0, -4.0, 100.0], [-4.0, 0.0, 100.0]],
    }
    (tmp_path / "map.yaml").write_text(yaml.safe_dump(meta))
    poses = np.column_stack([np.linspace(-10, 10, 12), np.zeros(12), np.zeros(12)])
    for name in ("a", "b"):
        np.savetxt(tmp_path / f"poses_{name}.txt", poses + (0, 0.5 * (name == "b"), 0))
    cfg = tiny_cfg("mulran", sessions=1, world="map", max_frames=3, stride=2)
    paths = simulate(
        cfg,
        tmp_path / "out",
        map_yaml=tmp_path / "map.yaml",
        pose_files=[tmp_path / "poses_a.txt", tmp_path / "poses_b.txt"],
        progress=False,
    )
    assert len(paths) == 2
    seq = open_sequence(paths[1], utm_origin=WRITERS["mulran"].utm_origin)
    assert len(seq) == 3
    np.testing.assert_allclose(seq.poses[:, :2], (poses[::2] + (0, 0.5, 0))[:3, :2], atol=1e-3)
    # the building spans x = 10..15 m (rows 40-60), a wall across the path ahead
    cloud = seq.lidar_scan(seq.nearest_lidar(0))
    ahead = cloud[(np.abs(cloud[:, 1]) < 1) & (cloud[:, 2] > 0.3)]
    x0 = seq.poses[0, 0]
    assert abs(ahead[:, 0].min() + x0 - 10.0) < 0.3
    # re-running keeps both sessions; a changed pose file re-simulates only its own session
    stamps = [(p / "session.json").stat().st_mtime_ns for p in paths]
    np.savetxt(tmp_path / "poses_b.txt", poses + (0, 1.0, 0))
    pose_files = [tmp_path / "poses_a.txt", tmp_path / "poses_b.txt"]
    simulate(cfg, tmp_path / "out", map_yaml=tmp_path / "map.yaml", pose_files=pose_files,
             progress=False)  # fmt: skip
    assert (paths[0] / "session.json").stat().st_mtime_ns == stamps[0]
    assert (paths[1] / "session.json").stat().st_mtime_ns != stamps[1]
    moved = open_sequence(paths[1], utm_origin=WRITERS["mulran"].utm_origin)
    np.testing.assert_allclose(moved.poses[:, 1], seq.poses[:, 1] + 0.5, atol=1e-3)


def test_map_world_from_a_point_cloud(tmp_path):
    """`simulate --map map.ply`: the building of a point-cloud map stands where its points do."""
    plyfile = pytest.importorskip("plyfile")
    rng = np.random.default_rng(0)
    wall = rng.uniform([10.0, -20.0], [15.0, 20.0], (20_000, 2))  # x 10..15 m ahead
    ground = rng.uniform([-30.0, -30.0], [30.0, 30.0], (20_000, 2))
    xyz = np.concatenate(
        [np.column_stack([wall, rng.uniform(0.6, 8.0, len(wall))]),
         np.column_stack([ground, rng.normal(0.0, 0.02, len(ground))])]
    )  # fmt: skip
    v = np.zeros(len(xyz), dtype=[("x", "f8"), ("y", "f8"), ("z", "f8")])
    v["x"], v["y"], v["z"] = xyz.T
    plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex")]).write(str(tmp_path / "map.ply"))
    poses = np.column_stack([np.linspace(-10, 0, 6), np.zeros(6), np.zeros(6)])
    np.savetxt(tmp_path / "poses.txt", poses)
    cfg = tiny_cfg("mulran", sessions=1, world="map", max_frames=2)
    (path,) = simulate(cfg, tmp_path / "out", map_yaml=tmp_path / "map.ply",
                       pose_files=[tmp_path / "poses.txt"], progress=False)  # fmt: skip
    seq = open_sequence(path, utm_origin=WRITERS["mulran"].utm_origin)
    cloud = seq.lidar_scan(seq.nearest_lidar(0))
    ahead = cloud[(np.abs(cloud[:, 1]) < 1) & (cloud[:, 2] > 0.3)]
    assert abs(ahead[:, 0].min() + seq.poses[0, 0] - 10.0) < 0.5


def test_real_map_redrive(real_maps: Path, tmp_path: Path):
    """A few frames of a real KAIST drive, re-driven in its real occupancy map."""
    cfg = tiny_cfg("mulran", world="map", max_frames=2, stride=20, radar_sub_rays=3)
    pose_file = real_maps / "kaist" / "poses_kaist01.txt"
    paths = simulate(
        cfg,
        tmp_path,
        map_yaml=real_maps / "kaist" / "map.yaml",
        pose_files=[pose_file],
        progress=False,
    )
    seq = open_sequence(paths[0], utm_origin=WRITERS["mulran"].utm_origin)
    real = np.loadtxt(pose_file)[::20][:2]
    np.testing.assert_allclose(seq.poses[:, :2], real[:, :2], atol=1e-3)
    assert len(seq.lidar_scan(seq.nearest_lidar(1))) > 1000 and seq.radar(1).power.max() > 0.3
