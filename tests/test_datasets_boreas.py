"""The Boreas reader against the format as Boreas documents it, against real pose rows, and
against the same simulated drive written in the MulRan layout."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from datasets_util import (
    AZ,
    BOREAS_HEAD,
    LIDAR_RIGHT_OF_RADAR,
    boreas_lidar_bin,
    boreas_radar_png,
    oxford_power,
    write_boreas,
    write_oxford,
)

from radar2lidar.config import load_config
from radar2lidar.datasets import conventions as cv
from radar2lidar.datasets.base import Sequence
from radar2lidar.datasets.boreas import BoreasSequence
from radar2lidar.datasets.factory import detect_layout, open_sequence
from radar2lidar.datasets.mulran import MulRanSequence
from radar2lidar.errors import DatasetError
from radar2lidar.geometry import compose, interpolate_poses
from radar2lidar.preprocessing.prepare import prepare_sequence
from radar2lidar.preprocessing.store import load_prepared
from radar2lidar.simulation.api import simulate
from radar2lidar.simulation.writers import BoreasWriter, MulRanWriter


def test_reads_the_documented_layout(tmp_path: Path):
    stamps = write_boreas(tmp_path, n=3, speed=4.0, forward=0.3)
    seq = open_sequence(tmp_path)
    assert isinstance(seq, BoreasSequence) and detect_layout(tmp_path) == "boreas"
    np.testing.assert_array_equal(seq.timestamps, stamps)
    s = 4.0 * (stamps - stamps[0]) / 1e6
    x, y = 3_422.85 + s * np.cos(0.3), 8_820.47 + s * np.sin(0.3)
    np.testing.assert_allclose(seq.poses, np.column_stack([x, y, np.full(3, 0.3)]), atol=1e-6)
    # default origin: the first radar pose rounded down to the 10 km grid
    assert seq.utm_origin == (620_000.0, 4_840_000.0)
    scan = seq.radar(1)
    np.testing.assert_array_equal(scan.power, oxford_power(1, 64) / np.float32(255))
    np.testing.assert_allclose(scan.bearings, -2 * np.pi * np.arange(AZ) / AZ, atol=1e-12)
    assert scan.range_resolution == 0.0596 and scan.timestamp == stamps[1]
    # the lidar: no offset in the plane, 0.21 m below the radar, turned 46.7 degrees right
    np.testing.assert_array_equal(seq.lidar_timestamps, stamps + 13_000)
    s = 4.0 * (stamps + 13_000 - stamps[0]) / 1e6
    x, y = 3_422.85 + s * np.cos(0.3), 8_820.47 + s * np.sin(0.3)
    np.testing.assert_allclose(seq.lidar_poses, np.column_stack([x, y, np.full(3, 0.3)]), atol=1e-6)
    cloud = seq.lidar_scan(0)
    ax, ay = -LIDAR_RIGHT_OF_RADAR, -LIDAR_RIGHT_OF_RADAR + np.pi / 2  # the lidar's axes, ours
    want = [
        [10 * np.cos(ax), 10 * np.sin(ax), -0.21, 7],
        [10 * np.cos(ay), 10 * np.sin(ay), -0.21, 9],
    ]
    np.testing.assert_allclose(cloud, want, atol=1e-5)
    assert seq.summary()["lidar_extrinsic"] == "published default"


def test_range_resolution_follows_the_sensor_upgrade(tmp_path: Path):
    before = write_boreas(tmp_path / "a", n=1, lidar=False)
    after = write_boreas(tmp_path / "b", n=1, t0=cv.BOREAS_UPGRADE_US + 1, lidar=False)
    assert BoreasSequence(tmp_path / "a").radar(0).range_resolution == 0.0596
    assert BoreasSequence(tmp_path / "b").radar(0).range_resolution == 0.04381
    forced = BoreasSequence(tmp_path / "b", range_resolution=0.05)
    assert forced.radar(0).range_resolution == 0.05 and before[0] < after[0]


# Rows of pyboreas' test/demo/gt/boreas-2021-09-02-11-42/applanix/*_poses.csv: the vehicle
# turning at 0.1 rad/s, 1 m/s. The lidar row lies between the two radar rows.
REAL_RADAR = """\
1630597336809892,623423.294289199,4848820.542835623,153.99076432064567,0.750695094993395,0.07267483177496449,0.02128160375557302,3.125523968265676,0.03207922894411082,0.2087209566961999,0.0943089406612946,-0.004140215171934569,0.022440109330283682
1630597337060502,623423.5082050095,4848820.562772625,153.9953364539807,0.96450559814032,0.12080137262351935,0.017555330773444826,3.121597156430871,0.03415012743530866,0.1825146942877941,0.11219248907078566,0.0002459330880899905,-0.0027692415236106253
"""  # noqa: E501
REAL_LIDAR = """\
1630597336969849,623423.4176512971,4848820.557450683,153.78387555117624,0.8795606969094355,0.09184981942227474,0.017980437364230772,-0.01943600114874835,-0.033717259386472964,0.6221509628751205,-0.10234313265521099,0.020646693584916987,0.0038603710834890746
"""  # noqa: E501


def test_real_radar_and_lidar_rows_give_one_vehicle_pose(tmp_path: Path):
    """The radar row (roll pi) and the lidar row (roll 0, heading of the opposite sense) of the
    same moment, each through its own frame, put the vehicle at the same place and yaw."""
    (tmp_path / "applanix").mkdir()
    (tmp_path / "applanix" / "radar_poses.csv").write_text(f"{BOREAS_HEAD}\n{REAL_RADAR}")
    (tmp_path / "applanix" / "lidar_poses.csv").write_text(f"{BOREAS_HEAD}\n{REAL_LIDAR}")
    for line in REAL_RADAR.splitlines():
        t = int(line.split(",")[0])
        boreas_radar_png(tmp_path / "radar" / f"{t}.png", oxford_power(0, 16), t)
    boreas_lidar_bin(tmp_path / "lidar" / "1630597336969849.bin", np.ones((1, 4)))
    seq = open_sequence(tmp_path)
    assert np.abs(seq.poses[:, 2] - [0.2087, 0.1825]).max() < 2e-3  # heading: forward from east
    from_radar = interpolate_poses(seq.timestamps, seq.poses, seq.lidar_timestamps)[0]
    from_lidar = seq.lidar_poses[0]
    assert np.hypot(*(from_radar[:2] - from_lidar[:2])) < 0.03
    assert abs(from_radar[2] - from_lidar[2]) < 3e-3  # measured 4e-4; the opposite sense: 1.24


def test_detects_boreas_before_oxford(tmp_path: Path):
    write_boreas(tmp_path / "boreas", n=1, lidar=False)
    write_oxford(tmp_path / "oxford", n=1)
    assert detect_layout(tmp_path / "boreas") == "boreas"
    assert detect_layout(tmp_path / "oxford") == "oxford"


def _raises(fn, path: Path, *words: str) -> None:
    with pytest.raises(DatasetError) as e:
        fn()
    assert e.value.path == path, e.value
    for w in words:
        assert w in str(e.value), e.value


def test_bad_input_names_the_file(tmp_path: Path):
    stamps = write_boreas(tmp_path, n=3)
    poses = tmp_path / "applanix" / "radar_poses.csv"
    text = poses.read_text()
    poses.write_text(text.replace("heading", "yaw"))
    _raises(lambda: BoreasSequence(tmp_path).poses, poses, "missing column", "heading")
    poses.write_text("\n".join(text.splitlines()[:3]) + "\n")  # ends before the scans
    _raises(lambda: BoreasSequence(tmp_path).poses, poses, "timestamps missing")
    poses.unlink()
    _raises(lambda: BoreasSequence(tmp_path).poses, poses, "file not found")
    poses.write_text(text)
    lidar = tmp_path / "lidar" / f"{stamps[0] + 13_000}.bin"
    lidar.write_bytes(np.zeros((5, 4), np.float32).tobytes())  # MulRan's 4 fields
    _raises(lambda: BoreasSequence(tmp_path).lidar_scan(0), lidar, "24 bytes", "6 float32")
    calib = tmp_path / "calib" / "T_radar_lidar.txt"
    calib.parent.mkdir()
    calib.write_text("1 0 0 0\n0 1 0 0\n0 0 1 0\n")
    _raises(lambda: BoreasSequence(tmp_path).lidar_scan(1), calib, "12 values", "4 x 4")
    calib.write_text("2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
    _raises(lambda: BoreasSequence(tmp_path).lidar_scan(1), calib, "not a rigid transform")
    png = tmp_path / "radar" / f"{stamps[1]}.png"
    boreas_radar_png(png, oxford_power(0, 16)[:300], int(stamps[1]))
    _raises(lambda: BoreasSequence(tmp_path).radar(1), png, "wrong shape 300 x 27")
    (tmp_path / "radar" / "notes.png").write_bytes(b"")  # not a stamp: not a scan
    assert len(BoreasSequence(tmp_path)) == 3


# --- the same drive in two layouts -------------------------------------------------------------
SIM = ["simulation.sessions=1", "simulation.route_length=120", "simulation.max_frames=6"]
SIM += ["simulation.lidar_columns=900"]


def _boreas_mulran_resolution(path: Path) -> Sequence:
    return BoreasSequence(path, range_resolution=cv.MULRAN_RANGE_RESOLUTION)


def _as_boreas(seq: MulRanSequence, root: Path) -> None:
    """Write a MulRan drive's radar codes, lidar points and poses through BoreasWriter, moved
    into Boreas' vehicle frame (the radar's): the same physical drive, another layout."""
    m = seq.radar_mount
    mount = np.array([m.x, m.y, m.yaw])
    to_radar = np.linalg.inv(cv.transform_matrix((m.x, m.y, m.z, 0.0, 0.0, m.yaw)))
    w = BoreasWriter(root)
    for i in range(len(seq)):
        codes = np.round(seq.radar(i).power * 255).astype(np.uint8)
        w.write_radar(int(seq.timestamps[i]), codes)
    for k, t in enumerate(seq.lidar_timestamps):
        pts = seq.lidar_scan(k).astype(np.float64)
        pts[:, :3] = pts[:, :3] @ to_radar[:3, :3].T + to_radar[:3, 3]
        w.write_lidar(int(t), pts.astype(np.float32))
    lidar = compose(seq.lidar_poses, mount)
    w.finish(
        seq.timestamps, compose(seq.poses, mount), seq.lidar_timestamps, seq.lidar_timestamps, lidar
    )


def test_one_drive_prepares_alike_in_mulran_and_boreas_layouts(tmp_path: Path):
    cfg = load_config("cpu", overrides=["simulation.layout=mulran", *SIM])
    mulran = simulate(cfg.simulation, tmp_path / "sim", progress=False)[0]
    seq = MulRanSequence(mulran, utm_origin=MulRanWriter.utm_origin)
    _as_boreas(seq, tmp_path / "boreas")
    a = load_prepared(prepare_sequence(mulran, tmp_path / "a", cfg.representation, progress=False))
    b = load_prepared(
        prepare_sequence(
            tmp_path / "boreas",
            tmp_path / "b",
            cfg.representation,
            progress=False,
            opener=_boreas_mulran_resolution,
        )
    )
    np.testing.assert_array_equal(a.timestamps, b.timestamps)
    np.testing.assert_array_equal(a.radar_sc, b.radar_sc)
    assert a.lidar_sc.any()
    same = np.mean(a.lidar_sc == b.lidar_sc)
    assert same > 0.99, same  # 99.7 % measured: float32 points may cross a voxel edge
    assert np.abs(a.lidar_sc.astype(int) - b.lidar_sc).mean() < 0.5


def test_cli_simulate_info_prepare_a_boreas_drive(tmp_path: Path):
    """What a user runs on a Boreas drive, from `simulate --layout boreas` to a prepared file
    (evaluate reads prepared files, whichever layout they came from)."""
    from typer.testing import CliRunner

    from radar2lidar.cli.main import app

    runner = CliRunner()
    sim, prep = tmp_path / "sim", tmp_path / "prep"
    sets = sum((["--set", s] for s in SIM[1:]), [])
    args = ["--preset", "cpu", "--layout", "boreas", "--sessions", "1", "--no-progress"]
    r = runner.invoke(app, ["simulate", *args, "--out", str(sim), *sets])
    assert r.exit_code == 0, r.output
    drive = sim / "session_00"
    r = runner.invoke(app, ["info", str(drive)])
    assert r.exit_code == 0 and "boreas" in r.output and "applanix" in r.output, r.output
    r = runner.invoke(app, ["prepare", str(drive), "--out", str(prep), "--no-progress"])
    assert r.exit_code == 0, r.output
    p = load_prepared(prep / "session_00.npz")
    assert len(p) == 6 and p.lidar_sc.any() and p.radar_sc.any()
