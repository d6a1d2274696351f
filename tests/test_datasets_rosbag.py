"""ROS bag reader: simulated drives read back equal to the same drive in the MulRan layout,
topic selection, message decoding, and bad bags refused with one error naming file and topic."""

from __future__ import annotations

import array
import pickle
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("rosbags")

from rosbag_util import AZ, BINS, PERIOD_NS, T0_NS, Bag, bag_path, drive_topics, radar_images
from typer.testing import CliRunner

from radar2lidar.cli.main import app
from radar2lidar.config import load_config
from radar2lidar.datasets.factory import detect_layout, open_sequence
from radar2lidar.datasets.gps import read_utm_track
from radar2lidar.datasets.ros_messages import radar_scan
from radar2lidar.datasets.rosbag import RosbagSequence
from radar2lidar.errors import DatasetError
from radar2lidar.simulation.api import simulate
from radar2lidar.simulation.rosbag_writer import GEO_ORIGIN
from radar2lidar.simulation.writers import WRITERS

LAYOUTS = ("rosbag1", "rosbag2")


# --- the same simulated drive in three layouts -----------------------------------------------
@pytest.fixture(scope="module")
def drives(tmp_path_factory) -> dict[str, Path]:
    sets = ["simulation.sessions=1", "simulation.route_length=100", "simulation.max_frames=5",
            "simulation.lidar_columns=900"]  # fmt: skip
    out = {}
    for layout in ("mulran", *LAYOUTS):
        cfg = load_config("cpu", overrides=[*sets, f"simulation.layout={layout}"]).simulation
        root = tmp_path_factory.mktemp(layout)
        out[layout] = simulate(cfg, root, progress=False, workers=1)[0]
    return out


def _mulran(drives: dict[str, Path]):
    return open_sequence(drives["mulran"], utm_origin=WRITERS["mulran"].utm_origin)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_simulated_bag_reads_back_as_the_mulran_drive(drives, layout):
    ref, seq = _mulran(drives), open_sequence(drives[layout])
    assert seq.layout == layout and seq.name == "session_00" and len(seq) == 5
    np.testing.assert_array_equal(seq.timestamps, ref.timestamps)
    np.testing.assert_allclose(seq.poses, ref.poses, atol=1e-6)
    np.testing.assert_array_equal(seq.lidar_timestamps, ref.lidar_timestamps)
    np.testing.assert_allclose(seq.lidar_poses, ref.lidar_poses, atol=1e-6)
    for i in range(len(seq)):
        a, b = seq.radar(i), ref.radar(i)
        np.testing.assert_array_equal(a.power, b.power)  # mono8, as MulRan's 8-bit PNGs
        np.testing.assert_allclose(a.bearings, b.bearings, atol=1e-12)
        assert a.range_resolution == b.range_resolution and a.timestamp == b.timestamp
    for k in range(len(seq.lidar_timestamps)):
        np.testing.assert_allclose(seq.lidar_scan(k), ref.lidar_scan(k), atol=1e-4)
    for field in ("x", "y", "z", "yaw"):
        assert getattr(seq.radar_mount, field) == pytest.approx(getattr(ref.radar_mount, field))
    gt = np.loadtxt(drives[layout] / "ground_truth_radar_poses.txt")
    np.testing.assert_allclose(seq.poses[:, :2], gt[:, 1:3], atol=1e-5)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_simulated_bag_gps_is_the_drive_on_a_north_west_plane(drives, layout):
    seq = open_sequence(drives[layout])
    t, xy = read_utm_track(drives[layout])  # the same track every GPS consumer reads
    times, poses = seq._timed_poses
    np.testing.assert_array_equal(t, times)
    expect = np.column_stack([poses[:, 1], -poses[:, 0]])  # world x east, y north
    np.testing.assert_allclose(xy, expect - expect[0], atol=0.01)
    assert seq.gps_topic == "/gps/fix" and GEO_ORIGIN[0] > 0


@pytest.mark.parametrize("layout", LAYOUTS)
def test_bag_paths_and_random_access(drives, layout):
    root = drives[layout]
    bag = next(root.glob("*.bag")) if layout == "rosbag1" else next(root.glob("*.db3"))
    assert detect_layout(root) == detect_layout(bag) == layout
    seq, direct = open_sequence(root), open_sequence(bag)
    assert direct.name == "session_00"
    order = [3, 0, 4, 1, 2, 2]  # jumps back and forth, and the same frame twice
    sequential = [seq.radar(i).power for i in range(len(seq))]
    for i in order:
        np.testing.assert_array_equal(direct.radar(i).power, sequential[i])
    clone = pickle.loads(pickle.dumps(direct))  # as prepare's worker processes get it
    np.testing.assert_array_equal(clone.radar(1).power, sequential[1])
    np.testing.assert_array_equal(clone.lidar_scan(0), seq.lidar_scan(0))


def test_info_prints_a_bag(drives):
    r = CliRunner().invoke(app, ["info", str(next(drives["rosbag1"].glob("*.bag")))])
    out = " ".join(r.output.split())
    assert r.exit_code == 0, r.output
    assert "rosbag1" in out and "radar frames │ 5" in out and "/odom" in out


# --- hand-built bags -----------------------------------------------------------------------
@pytest.fixture(params=LAYOUTS)
def ros2(request) -> bool:
    return request.param == "rosbag2"


def _write(tmp_path: Path, ros2: bool, edit=None, **kw) -> Path:
    bag = Bag(ros2)
    topics = drive_topics(bag, **kw)
    if edit is not None:
        edit(bag, topics)
    return bag.write(bag_path(tmp_path, ros2), topics)


def _refused(path: Path, read, *words: str) -> str:
    with pytest.raises(DatasetError) as e:
        read()
    assert e.value.path == path, e.value
    for w in words:
        assert w in e.value.problem, e.value
    return e.value.problem


def test_hand_built_bag(tmp_path, ros2):
    seq = RosbagSequence(_write(tmp_path, ros2))
    np.testing.assert_array_equal(seq.timestamps, (T0_NS + PERIOD_NS * np.arange(3)) // 1000)
    scan = seq.radar(1)
    assert scan.power.shape == (AZ, BINS) and scan.power.dtype == np.float32
    np.testing.assert_array_equal(scan.power, radar_images(3)[1] / np.float32(255))
    assert scan.bearings[0] == 0 and scan.bearings[4] == pytest.approx(-2 * np.pi * 4 / AZ)
    assert scan.range_resolution == 0.0595
    assert (seq.radar_mount.x, seq.radar_mount.z) == (1.0, 2.0)  # from /tf_static
    np.testing.assert_allclose(seq.poses[:, 0], [0, 1, 2], atol=1e-9)
    np.testing.assert_allclose(seq.poses[:, 2], 0.1, atol=1e-12)
    cloud = seq.lidar_scan(0)  # the NaN point (no return) dropped
    np.testing.assert_array_equal(cloud, [[1, 0, 0, 5], [0, 2, 0, 6]])
    assert seq.lidar_timestamps[0] == (T0_NS + 10**7) // 1000
    t, xy = seq.gps_track()
    assert xy[0].tolist() == [0, 0] and xy[1, 0] == pytest.approx(1.109, abs=0.01)  # 1e-5 deg N
    assert abs(xy[1, 1]) < 1e-6 and len(t) == len(seq._timed_poses[0])


def test_mcap_storage(tmp_path):
    bag = Bag(True)
    folder = bag.write(tmp_path / "drive", drive_topics(bag), mcap=True)
    ref = RosbagSequence(_write(tmp_path / "db3", True))
    for path in (folder, folder / "drive.mcap"):
        assert detect_layout(path) == "rosbag2"
        seq = open_sequence(path)
        np.testing.assert_array_equal(seq.timestamps, ref.timestamps)
        np.testing.assert_array_equal(seq.radar(2).power, ref.radar(2).power)
        np.testing.assert_array_equal(seq.lidar_scan(0), ref.lidar_scan(0))
        np.testing.assert_allclose(seq.poses, ref.poses)


def test_two_radar_topics_need_radar_topic(tmp_path, ros2):
    def second(bag, topics):
        topics["/radar_b"] = [(t, bag.image(t, img[::-1])) for (t, _), img in
                              zip(topics["/radar"], radar_images(3), strict=True)]  # fmt: skip

    path = _write(tmp_path, ros2, second)
    _refused(path, lambda: RosbagSequence(path), "several radar topics", "/radar, /radar_b",
             "radar_topic=")  # fmt: skip
    seq = open_sequence(path, radar_topic="/radar_b")
    np.testing.assert_array_equal(seq.radar(0).power, radar_images(3)[0][::-1] / np.float32(255))
    _refused(path, lambda: RosbagSequence(path, radar_topic="/odom"), "/odom", "not a")
    r = CliRunner().invoke(app, ["info", str(path)])
    assert r.exit_code == 2 and "several radar topics" in " ".join(r.output.split())
    r = CliRunner().invoke(app, ["info", str(path), "--radar-topic", "/radar_b"])
    assert r.exit_code == 0, r.output


def test_mono16_big_endian_and_pose_stamped(tmp_path, ros2):
    img = np.arange(AZ * BINS, dtype=np.uint16).reshape(AZ, BINS) * 97

    def edit(bag, topics):
        topics["/radar"] = [(t, bag.image(t, img, "mono16", big=True)) for t, _ in topics["/radar"]]
        topics["/odom"] = [(t, bag.pose_stamped(t, 3.0, 4.0, -1.0)) for t, _ in topics["/odom"]]

    seq = RosbagSequence(_write(tmp_path, ros2, edit))
    np.testing.assert_array_equal(seq.radar(2).power, img / np.float32(65535))
    np.testing.assert_allclose(seq.poses, [[3.0, 4.0, -1.0]] * 3, atol=1e-12)
    assert "PoseStamped" in seq.summary()["pose_source"]


def test_lidar_frame_moved_by_tf_static_and_missing_intensity(tmp_path, ros2):
    pts = np.array([[1, 0, 0], [0, 1, 0]], np.float32)

    def edit(bag, topics):
        topics["/points"] = [(t, bag.cloud(t, pts, ("x", "y", "z"), frame="lidar"))
                             for t, _ in topics["/points"]]  # fmt: skip
        lidar = bag.tf_static(0, "lidar", 0.0, 0.0, 1.5, np.pi / 2)
        topics["/tf_static"].append((topics["/tf_static"][0][0] + 1, lidar))

    cloud = RosbagSequence(_write(tmp_path, ros2, edit)).lidar_scan(1)
    np.testing.assert_allclose(cloud, [[0, 1, 1.5, 0], [-1, 0, 1.5, 0]], atol=1e-6)


def test_a_live_message_converts_as_a_bag_message():
    """What an rclpy subscriber receives (plain attributes, `data` a byte array) gives the scan
    the bag reader gives."""
    img = radar_images(1)[0]
    stamp = SimpleNamespace(sec=1_700_000_000, nanosec=250_000_999)
    msg = SimpleNamespace(header=SimpleNamespace(stamp=stamp, frame_id="radar"), height=AZ,
                          width=BINS, encoding="mono8", is_bigendian=0, step=BINS,
                          data=array.array("B", img.tobytes()))  # fmt: skip
    scan = radar_scan(msg, 0.05)
    np.testing.assert_array_equal(scan.power, img / np.float32(255))
    assert scan.timestamp == 1_700_000_000_250_000 and scan.range_resolution == 0.05
    assert scan.bearings[1] == pytest.approx(-2 * np.pi / AZ)


# --- bad bags: one error naming the file and the topic ---------------------------------------
def test_truncated_bag(tmp_path, ros2):
    path = _write(tmp_path, ros2)
    f = path / "drive.db3" if ros2 else path
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    _refused(path, lambda: RosbagSequence(path), "truncated or corrupt bag")


def test_corrupt_radar_message_names_its_topic(tmp_path):
    path = _write(tmp_path, False)
    data = bytearray(path.read_bytes())
    k = data.find(b"mono8")  # the first image's encoding string: its length prefix is before it
    data[k - 4 : k] = (10**6).to_bytes(4, "little")
    path.write_bytes(bytes(data))
    seq = RosbagSequence(path)
    _refused(path, lambda: seq.radar(0), "/radar:", "message 0")


def test_wrong_image_encoding(tmp_path, ros2):
    def edit(bag, topics):
        topics["/radar"] = [(t, bag.image(t, np.zeros((AZ, BINS), np.uint8), "bgr8"))
                            for t, _ in topics["/radar"]]  # fmt: skip

    path = _write(tmp_path, ros2, edit)
    seq = RosbagSequence(path)
    _refused(path, lambda: seq.radar(1), "/radar:", "message 1", "'bgr8'", "mono8 or mono16")


def test_missing_radar_topic(tmp_path, ros2):
    path = _write(tmp_path, ros2, lambda bag, topics: topics.pop("/radar"))
    _refused(path, lambda: open_sequence(path), "no radar topic", "sensor_msgs/msg/Image",
             "/odom (nav_msgs/msg/Odometry)")  # fmt: skip


def test_non_monotonic_header_stamps(tmp_path, ros2):
    def edit(bag, topics):
        (t0, m0), (t1, m1) = topics["/radar"][:2]
        topics["/radar"][:2] = [(t0, m1), (t1, m0)]  # received in order, stamped out of order

    path = _write(tmp_path, ros2, edit)
    seq = RosbagSequence(path)
    _refused(path, lambda: seq.timestamps, "/radar:", "header stamps not increasing", "message 1")


def test_poses_must_cover_the_radar(tmp_path, ros2):
    def edit(bag, topics):
        topics["/odom"] = [m for m in topics["/odom"] if m[0] > T0_NS + PERIOD_NS]

    path = _write(tmp_path, ros2, edit)
    _refused(path, lambda: RosbagSequence(path).poses, "/odom:", "outside the pose span")
    assert RosbagSequence(path).summary_without_poses_if_broken()["length_km"] is None


def test_without_rosbags_installed(tmp_path, monkeypatch):
    path = _write(tmp_path, False)
    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)  # import fails
    _refused(path, lambda: open_sequence(path), "pip install 'radar2lidar[ros]'")
