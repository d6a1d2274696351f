"""Fuzzing every reader: any input ends in a DatasetError naming the file, or in a valid result.

Valid files from the writers in datasets_util are edited at random (bytes, lines, fields, image
sizes, bit depths, metadata, arrays). A reader may accept the edit (its result is then checked:
finite arrays of the right shapes), or refuse it with a DatasetError whose path is the edited
file. Anything else (another exception, a NaN in a result, a hang) fails. R2L_FUZZ_EXAMPLES sets
the examples per reader (default 40); R2L_FUZZ_REPORT=path.json records how many ran.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import os
import shutil
import signal
import struct
import tempfile
import zlib
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from datasets_util import (
    AZ,
    boreas_lidar_bin,
    boreas_radar_png,
    mulran_polar_png,
    ouster_bin,
    oxford_power,
    oxford_radar_png,
    velodyne_bin,
    write_boreas,
    write_ins,
    write_mulran,
    write_oxford,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from radar2lidar.datasets.boreas import BoreasSequence
from radar2lidar.datasets.mulran import MulRanSequence
from radar2lidar.datasets.occupancy_map import load_occupancy_map, load_pose_file
from radar2lidar.datasets.oxford import OxfordSequence
from radar2lidar.errors import DatasetError
from radar2lidar.preprocessing.store import load_prepared, save_prepared

EXAMPLES = int(os.environ.get("R2L_FUZZ_EXAMPLES", "40"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=True,  # the same inputs every run: CI failures reproduce
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
COUNTS: Counter[str] = Counter()
OUTCOMES: Counter[str] = Counter()
TIMEOUT_S = 20


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    for template in _MULRAN.values():
        shutil.rmtree(template.parent, ignore_errors=True)
    if os.environ.get("R2L_FUZZ_REPORT"):
        report = {k: {"inputs": COUNTS[k], "refused": OUTCOMES[k]} for k in sorted(COUNTS)}
        Path(os.environ["R2L_FUZZ_REPORT"]).write_text(json.dumps(report, indent=2) + "\n")


class Hang(Exception):
    pass


@contextlib.contextmanager
def _time_limit(seconds: float) -> Iterator[None]:
    def fire(*_):
        raise Hang(f"no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def outcome(name: str, read: Callable[[], object], allowed: Callable[[Path], bool]) -> object:
    """Run `read`; a DatasetError must name an allowed path. Returns the result, or None."""
    COUNTS[name] += 1
    with _time_limit(TIMEOUT_S):
        try:
            return read()
        except DatasetError as e:
            assert allowed(e.path), f"the error names {e.path}: {e}"
            assert e.problem.strip(), "an error without a problem"
            OUTCOMES[name] += 1
            return None


def finite(*arrays: np.ndarray) -> None:
    for a in arrays:
        a = np.asarray(a)
        assert a.dtype.kind in "biuf", a.dtype
        assert np.isfinite(a).all(), "NaN or inf in a result"


@contextlib.contextmanager
def workdir() -> Iterator[Path]:
    with tempfile.TemporaryDirectory(prefix="r2l-fuzz-") as d:
        yield Path(d)


_MULRAN: dict[int, Path] = {}


@contextlib.contextmanager
def mulran_copy(n: int) -> Iterator[Path]:
    """`write_mulran(root, n)`, hard-linked from one written copy (its 1.3 MB PNGs are slow to
    encode); `unlinked` before editing a file, or the edit reaches the template."""
    if n not in _MULRAN:
        _MULRAN[n] = Path(tempfile.mkdtemp(prefix="r2l-fuzz-mulran-")) / "drive"
        write_mulran(_MULRAN[n], n=n)
    with workdir() as d:
        shutil.copytree(_MULRAN[n], d / "drive", copy_function=os.link)
        yield d / "drive"


def unlinked(path: Path) -> Path:
    path.unlink()
    return path


# --- edits -----------------------------------------------------------------------------------
ODD_VALUES = ["nan", "NaN", "inf", "-inf", "1e309", "-1e999", "9" * 25, "-" + "9" * 25, "",
              " ", "abc", "0x10", "1_0", "1e-320", "\u0663", "\x00", "+", "-", "1.5", "-0",
              "1e18", "-1", "0", "3.4e38", "99999999999999999999.5"]  # fmt: skip


@st.composite
def edited_text(draw, text: str, sep: str = ",") -> bytes:
    """`text` with 1-3 random edits: lines dropped, duplicated, swapped, truncated or blanked;
    a field replaced by an odd value or random text; a column added or removed; raw bytes."""
    lines = text.splitlines()
    for _ in range(draw(st.integers(1, 3))):
        if not lines:
            lines = [""]
        k = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["drop", "dup", "swap", "field", "field", "field", "extra",
                                   "ragged", "blank", "cut", "bytes", "reverse"]))  # fmt: skip
        line = lines[k]
        fields = line.split(sep) if sep else line.split()
        if op == "drop":
            del lines[k]
        elif op == "dup":
            lines.insert(k, line)
        elif op == "swap":
            j = draw(st.integers(0, len(lines) - 1))
            lines[k], lines[j] = lines[j], line
        elif op == "field":
            i = draw(st.integers(0, max(0, len(fields) - 1)))
            fields[i : i + 1] = [draw(st.sampled_from(ODD_VALUES) | st.text(max_size=8))]
            lines[k] = (sep or " ").join(fields)
        elif op == "extra":
            lines[k] = line + (sep or " ") + draw(st.sampled_from(ODD_VALUES))
        elif op == "ragged":
            lines[k] = (sep or " ").join(fields[: draw(st.integers(0, max(0, len(fields) - 1)))])
        elif op == "blank":
            lines.insert(k, draw(st.sampled_from(["", " ", "\t", "#", ","])))
        elif op == "cut":
            lines = lines[:k] + [line[: draw(st.integers(0, len(line)))]]
        elif op == "reverse":
            lines = lines[:1] + lines[1:][::-1]
        else:
            lines[k] = line + draw(st.binary(min_size=1, max_size=12)).decode("latin-1")
    out = "\n".join(lines) + draw(st.sampled_from(["\n", "", "\r\n"]))
    return out.encode("latin-1", errors="replace") if draw(st.booleans()) else out.encode()


@st.composite
def edited_bytes(draw, data: bytes) -> bytes:
    """Random bytes, a truncation, flipped bytes, or an inserted block."""
    op = draw(st.sampled_from(["random", "truncate", "flip", "insert"]))
    if op == "random":
        return draw(st.binary(max_size=2048))
    if op == "truncate":
        return data[: draw(st.integers(0, len(data) - 1))]
    buf = bytearray(data)
    if op == "flip":
        for _ in range(draw(st.integers(1, 8))):
            buf[draw(st.integers(0, len(buf) - 1))] = draw(st.integers(0, 255))
        return bytes(buf)
    k = draw(st.integers(0, len(buf)))
    return bytes(buf[:k]) + draw(st.binary(min_size=1, max_size=64)) + bytes(buf[k:])


def png_with_size(data: bytes, width: int, height: int) -> bytes:
    """`data` (a PNG) with its IHDR claiming another size, CRC fixed: a header that lies."""
    ihdr = bytearray(data[12:29])
    ihdr[4:12] = struct.pack(">II", width, height)
    return data[:12] + bytes(ihdr) + struct.pack(">I", zlib.crc32(bytes(ihdr))) + data[33:]


def image_edit(draw, img: np.ndarray, path: Path) -> None:
    """Write `img` (uint8) edited: another size, bit depth or mode, or broken bytes."""
    op = draw(st.sampled_from(["pixels", "shape", "mode", "bytes", "header", "transpose"]))
    if op == "pixels":  # still a well-formed image: other values, some of them 0 or 255
        out = img.copy()
        idx = draw(st.lists(st.integers(0, img.size - 1), min_size=1, max_size=50))
        out.flat[idx] = draw(st.sampled_from([0, 1, 254, 255]))
        Image.fromarray(out, mode="L").save(path)
    elif op == "shape":
        h = draw(st.sampled_from([0, 1, img.shape[0] - 1, img.shape[0], img.shape[0] + 1]))
        w = draw(st.sampled_from([1, 5, 11, 12, img.shape[1] - 1, img.shape[1], img.shape[1] + 3]))
        out = np.resize(img, (max(h, 1), w))
        Image.fromarray(out, mode="L").save(path)
    elif op == "transpose":
        Image.fromarray(np.ascontiguousarray(img.T), mode="L").save(path)
    elif op == "mode":
        mode = draw(st.sampled_from(["I;16", "F", "RGB", "RGBA", "LA", "1", "P"]))
        im = Image.fromarray(img, mode="L")
        im = im.convert(mode) if mode != "I;16" else Image.fromarray(img.astype(np.uint16) * 257)
        buf = io.BytesIO()
        im.save(buf, format="TIFF" if mode == "F" else "PNG")  # F: a TIFF under a .png name
        path.write_bytes(buf.getvalue())
    elif op == "header":
        Image.fromarray(img, mode="L").save(path)
        size = draw(st.sampled_from([(0, 0), (1, 1), (70000, 70000), (2**31 - 1, 3)]))
        path.write_bytes(png_with_size(path.read_bytes(), *size))
    else:
        Image.fromarray(img, mode="L").save(path, compress_level=1)
        path.write_bytes(draw(edited_bytes(path.read_bytes())))


# --- radar images ------------------------------------------------------------------------------
@FUZZ
@given(st.data())
def test_oxford_radar_png(data):
    """Oxford polar PNGs: bytes, sizes, bit depths, encoder counts, azimuth timestamps."""
    with workdir() as root:
        stamps = write_oxford(root, n=2, bins=32)
        f = root / "radar" / f"{stamps[1]}.png"
        meta_op = data.draw(st.sampled_from(["image", "encoder", "azimuth_ts", "zero_row"]))
        az_ts = stamps[1] + np.arange(AZ, dtype=np.int64) * 625
        encoder = np.round(np.arange(AZ) * 5600 / AZ).astype(np.uint16)
        power = oxford_power(1, 32)
        if meta_op == "encoder":
            idx = data.draw(st.lists(st.integers(0, AZ - 1), min_size=1, max_size=5))
            encoder[idx] = data.draw(st.sampled_from([5599, 5600, 65535, 0]))
            if data.draw(st.booleans()):
                encoder = encoder[::-1].copy()
            oxford_radar_png(f, power, az_ts, encoder)
        elif meta_op == "azimuth_ts":
            k = data.draw(st.integers(1, AZ - 1))
            az_ts[k] = data.draw(st.sampled_from([az_ts[k - 1], az_ts[k - 1] - 1, -1, 2**62, 0]))
            oxford_radar_png(f, power, az_ts, encoder)
        elif meta_op == "zero_row":
            power[data.draw(st.integers(0, AZ - 1))] = 0
            oxford_radar_png(f, power, az_ts, encoder)
        else:
            img = np.asarray(Image.open(f))
            image_edit(data.draw, img, f)
        seq = OxfordSequence(root)

        def read():
            scan = seq.radar(1)
            return scan, seq.azimuth_timestamps(1)

        res = outcome("oxford radar png", read, lambda p: p == f)
        if res is not None:
            scan, az = res
            assert scan.power.shape == (AZ, 32) and scan.bearings.shape == (AZ,)
            finite(scan.power, scan.bearings)
            assert az.shape == (AZ,) and (np.diff(az) > 0).all()


@FUZZ
@given(st.data())
def test_mulran_polar_png(data):
    with mulran_copy(1) as root:
        f = unlinked(next((root / "sensor_data" / "radar" / "polar").glob("*.png")))
        img = np.random.default_rng(0).integers(1, 50, size=(3360, AZ), dtype=np.uint8)
        if data.draw(st.booleans()):
            img = img.copy()
            img[:, data.draw(st.integers(0, AZ - 1))] = 0  # an empty azimuth
            mulran_polar_png(f, img)
        else:
            image_edit(data.draw, img, f)
        res = outcome("mulran polar png", lambda: MulRanSequence(root).radar(0), lambda p: p == f)
        if res is not None:
            assert res.power.shape == (AZ, img.shape[0])
            finite(res.power, res.bearings)


@FUZZ
@given(st.data())
def test_boreas_radar_png(data):
    """Boreas polar PNGs (Oxford's metadata columns, named mid-sweep): bytes, sizes, bit depths,
    encoder counts, empty rows."""
    with workdir() as root:
        stamps = write_boreas(root, n=2, bins=32, lidar=False)
        f = root / "radar" / f"{stamps[1]}.png"
        meta_op = data.draw(st.sampled_from(["image", "encoder", "zero_row"]))
        power = oxford_power(1, 32)
        if meta_op == "encoder":
            encoder = np.round(np.arange(AZ) * 5600 / AZ).astype(np.uint16)
            idx = data.draw(st.lists(st.integers(0, AZ - 1), min_size=1, max_size=5))
            encoder[idx] = data.draw(st.sampled_from([5599, 5600, 65535, 0]))
            az_ts = int(stamps[1]) + (np.arange(AZ, dtype=np.int64) - 199) * 625
            oxford_radar_png(f, power, az_ts, encoder)
        elif meta_op == "zero_row":
            power[data.draw(st.integers(0, AZ - 1))] = 0
            boreas_radar_png(f, power, int(stamps[1]))
        else:
            image_edit(data.draw, np.asarray(Image.open(f)), f)
        res = outcome("boreas radar png", lambda: BoreasSequence(root).radar(1), lambda p: p == f)
        if res is not None:
            assert res.power.shape == (AZ, 32) and res.bearings.shape == (AZ,)
            finite(res.power, res.bearings)


# --- point files -----------------------------------------------------------------------------
HUGE = [np.nan, np.inf, -np.inf, 3.4e38, -3.4e38, 1e30, 1e-45, 0.0]


@st.composite
def edited_points(draw, n: int = 50) -> tuple[np.ndarray | None, bytes | None]:
    """(points, None) with odd values written in, or (None, raw bytes) of a broken file."""
    pts = np.random.default_rng(draw(st.integers(0, 3))).normal(0, 20, (n, 4)).astype(np.float32)
    op = draw(st.sampled_from(["values", "values", "bytes", "empty"]))
    if op == "values":
        for _ in range(draw(st.integers(1, 4))):
            pts[draw(st.integers(0, n - 1)), draw(st.integers(0, 3))] = draw(st.sampled_from(HUGE))
        return pts, None
    if op == "empty":
        return np.zeros((0, 4), np.float32), None
    return None, draw(edited_bytes(pts.tobytes()))


@FUZZ
@given(edited_points())
def test_ouster_bin(edit):
    pts, raw = edit
    with mulran_copy(2) as root:
        f = unlinked(sorted((root / "sensor_data" / "Ouster").glob("*.bin"))[0])
        ouster_bin(f, pts) if raw is None else f.write_bytes(raw)
        res = outcome("ouster bin", lambda: MulRanSequence(root).lidar_scan(0), lambda p: p == f)
        if res is not None:
            assert res.ndim == 2 and res.shape[1] == 4
            finite(res)


@FUZZ
@given(edited_points(), st.booleans())
def test_velodyne_bin_and_png(edit, stray_png):
    """Velodyne .bin point files; a stray .png among them (the SDK's raw format, which the
    reader does not use) must change nothing."""
    pts, raw = edit
    with workdir() as root:
        stamps = write_oxford(root, n=2, bins=16, lidar=True)
        listed = len(OxfordSequence(root, lidar="left").lidar_timestamps)
        folder = root / "velodyne_left"
        f = sorted(folder.glob("*.bin"))[0]
        velodyne_bin(f, pts) if raw is None else f.write_bytes(raw)
        if stray_png:
            (folder / f"{stamps[0] + 1}.png").write_bytes(b"\x89PNG garbage")
        seq = OxfordSequence(root, lidar="left")
        res = outcome("velodyne bin", lambda: seq.lidar_scan(0), lambda p: p == f)
        assert len(seq.lidar_timestamps) == listed
        if res is not None:
            assert res.ndim == 2 and res.shape[1] == 4
            finite(res)


@FUZZ
@given(edited_points())
def test_boreas_lidar_bin(edit):
    """Boreas lidar .bin files (N x 6 float32: x, y, z, intensity, ring, time)."""
    pts, raw = edit
    with workdir() as root:
        write_boreas(root, n=2, bins=16)
        f = sorted((root / "lidar").glob("*.bin"))[0]
        boreas_lidar_bin(f, pts) if raw is None else f.write_bytes(raw)
        res = outcome(
            "boreas lidar bin", lambda: BoreasSequence(root).lidar_scan(0), lambda p: p == f
        )
        if res is not None:
            assert res.ndim == 2 and res.shape[1] == 4
            finite(res)


# --- ROS bags --------------------------------------------------------------------------------
needs_rosbags = pytest.mark.skipif(
    importlib.util.find_spec("rosbags") is None, reason="rosbags (the 'ros' extra) not installed"
)


def _read_bag(path: Path):
    from radar2lidar.datasets.rosbag import RosbagSequence

    seq = RosbagSequence(path)
    radar = [seq.radar(i) for i in range(len(seq))]
    lidar = [seq.lidar_scan(k) for k in range(len(seq.lidar_timestamps))]
    return seq, radar, lidar, seq.poses, seq.lidar_poses, seq.radar_mount


def _check_bag(res) -> None:
    seq, radar, lidar, poses, lidar_poses, mount = res
    assert poses.shape == (len(seq), 3) and lidar_poses.shape == (len(lidar), 3)
    assert seq.timestamps.dtype == np.int64 and (np.diff(seq.timestamps) > 0).all()
    for scan in radar:
        assert scan.power.ndim == 2 and scan.bearings.shape == scan.power.shape[:1]
        assert scan.power.min() >= 0 and scan.power.max() <= 1
        finite(scan.power, scan.bearings)
    for cloud in lidar:
        assert cloud.ndim == 2 and cloud.shape[1] == 4 and cloud.dtype == np.float32
        finite(cloud)
    finite(poses, lidar_poses, [mount.x, mount.y, mount.z, mount.yaw])


@needs_rosbags
@FUZZ
@given(st.data(), st.booleans())
def test_rosbag_bytes(data, ros2):
    """ROS bags: a ROS 1 .bag or a ROS 2 .db3 truncated, flipped or spliced, or a ROS 2
    metadata.yaml edited; every error names the bag."""
    from rosbag_util import Bag, bag_path, drive_topics

    with workdir() as root:
        bag = Bag(ros2)
        path = bag.write(bag_path(root, ros2), drive_topics(bag))
        f = path / data.draw(st.sampled_from(["drive.db3", "metadata.yaml"])) if ros2 else path
        if f.name == "metadata.yaml":
            f.write_bytes(data.draw(edited_text(f.read_text(), sep=":")))
        else:
            f.write_bytes(data.draw(edited_bytes(f.read_bytes())))
        res = outcome("rosbag bytes", lambda: _read_bag(path), lambda p: p == path)
        if res is not None:
            _check_bag(res)


@st.composite
def odd_message(draw, bag, topics: dict) -> None:
    """One message of `topics` replaced by an odd one: an image of another encoding or size,
    a cloud without fields or with a lying layout, a non-finite pose, a degenerate transform,
    or two messages stamped out of order."""
    t = bag.t
    topic = draw(st.sampled_from(["/radar", "/points", "/odom", "/tf_static", "order"]))
    k = 0 if topic == "/tf_static" else draw(st.integers(0, 2))
    if topic == "order":
        name = draw(st.sampled_from(["/radar", "/points", "/odom"]))
        (t0, m0), (t1, m1) = topics[name][:2]
        topics[name][:2] = [(t0, m1), (t1, m0)]
        return
    stamp, old = topics[topic][k]
    if topic == "/radar":
        h = draw(st.sampled_from([0, 1, 16]))
        w = draw(st.sampled_from([0, 1, 24]))
        nbytes = draw(st.sampled_from([0, h * w, 2 * h * w, h * w + 1]))
        msg = t["sensor_msgs/msg/Image"](
            header=old.header, height=h, width=w, is_bigendian=draw(st.integers(0, 1)),
            encoding=draw(st.sampled_from(["mono8", "mono16", "bgr8", "8UC1", "", "rgba16"])),
            step=draw(st.sampled_from([0, w, 2 * w, w + 3])), data=np.ones(nbytes, np.uint8),
        )  # fmt: skip
    elif topic == "/points":
        field = t["sensor_msgs/msg/PointField"]
        names = draw(st.lists(st.sampled_from(["x", "y", "z", "intensity", "ring"]),
                              min_size=0, max_size=5, unique=True))  # fmt: skip
        fields = [field(name=n, offset=draw(st.sampled_from([0, 4 * j, 13, 2**20])),
                        datatype=draw(st.sampled_from([7, 7, 8, 2, 0, 9])), count=1)
                  for j, n in enumerate(names)]  # fmt: skip
        step = draw(st.sampled_from([0, 16, 3, 32]))
        n = draw(st.sampled_from([0, 1, 5]))
        vals = draw(st.sampled_from([0.0, np.nan, np.inf, 1e30, 3.0]))
        data = np.full(n * 8, vals, "<f4").view(np.uint8)[: draw(st.sampled_from([n * 32, 7]))]
        msg = t["sensor_msgs/msg/PointCloud2"](
            header=old.header, height=draw(st.sampled_from([1, 0, 2])), width=n, fields=fields,
            is_bigendian=draw(st.booleans()), point_step=step,
            row_step=draw(st.sampled_from([step * n, 0, 1])), data=data, is_dense=False,
        )  # fmt: skip
    elif topic == "/odom":
        value = draw(st.sampled_from([np.nan, np.inf, 1e308, 0.0]))
        msg = bag.odometry(stamp, value, 0.0, 0.0)
        msg.pose.pose.orientation.w = draw(st.sampled_from([0.0, 1.0, np.nan]))
    else:
        msg = bag.tf_static(stamp, draw(st.sampled_from(["radar", "base_link", ""])),
                            draw(st.sampled_from([0.0, np.nan, 1e300])), 0.0, 0.0, 0.0)  # fmt: skip
        msg.transforms[0].transform.rotation.w = draw(st.sampled_from([0.0, 1.0, np.inf]))
        msg.transforms[0].header.frame_id = draw(st.sampled_from(["base_link", "radar"]))
    topics[topic][k] = (stamp, msg)


@needs_rosbags
@FUZZ
@given(st.data(), st.booleans())
def test_rosbag_messages(data, ros2):
    """Well-formed bags holding odd messages: images, clouds, poses, transforms, stamps."""
    from rosbag_util import Bag, bag_path, drive_topics

    with workdir() as root:
        bag = Bag(ros2)
        topics = drive_topics(bag)
        data.draw(odd_message(bag, topics))
        path = bag.write(bag_path(root, ros2), topics)
        res = outcome("rosbag messages", lambda: _read_bag(path), lambda p: p == path)
        if res is not None:
            _check_bag(res)


# --- index and pose files ------------------------------------------------------------------
@FUZZ
@given(st.data(), st.sampled_from(["velodyne_left.timestamps", "radar.timestamps"]))
def test_timestamps_files(data, name):
    """*.timestamps indexes; radar.timestamps is not read (names come from the PNGs), so an
    edit of it must change nothing."""
    with workdir() as root:
        write_oxford(root, n=3, bins=16, lidar=True)
        f = root / name
        f.write_bytes(data.draw(edited_text(f.read_text(), sep="")))
        seq = OxfordSequence(root, lidar="left")

        def read():
            return seq.timestamps, seq.lidar_timestamps, seq.lidar_poses

        res = outcome("timestamps files", read, lambda p: p == f)
        if res is not None:
            t, lt, lp = res
            assert t.dtype == lt.dtype == np.int64 and (np.diff(lt) > 0).all()
            assert lp.shape == (len(lt), 3)
            finite(lp)


def _check_poses(seq, n: int) -> None:
    assert seq.poses.shape == (n, 3)
    finite(seq.poses)


@FUZZ
@given(st.data())
def test_radar_odometry_csv(data):
    with workdir() as root:
        write_oxford(root, n=4, bins=16)
        f = root / "gt" / "radar_odometry.csv"
        f.write_bytes(data.draw(edited_text(f.read_text())))
        seq = OxfordSequence(root, pose_source="odometry")
        res = outcome("radar_odometry.csv", lambda: seq.poses, lambda p: p == f)
        if res is not None:
            _check_poses(seq, 4)


@FUZZ
@given(st.data())
def test_ins_csv(data):
    with workdir() as root:
        stamps = write_oxford(root, n=3, bins=16)
        t = np.arange(stamps[0] - 100_000, stamps[-1] + 200_000, 50_000)
        write_ins(root, t, 5_735_000 + 0.1 * np.arange(len(t)), np.full(len(t), 620_000.0), 0.3)
        f = root / "gps" / "ins.csv"
        f.write_bytes(data.draw(edited_text(f.read_text())))
        seq = OxfordSequence(root, pose_source="ins")
        res = outcome("ins.csv", lambda: seq.poses, lambda p: p == f)
        if res is not None:
            _check_poses(seq, 3)


@FUZZ
@given(st.data())
def test_global_pose_csv(data):
    with mulran_copy(3) as root:
        f = root / "global_pose.csv"
        text = f.read_text()
        unlinked(f).write_bytes(data.draw(edited_text(text)))
        seq = MulRanSequence(root)

        def read():
            return seq.poses, seq.lidar_poses

        res = outcome("global_pose.csv", read, lambda p: p == f)
        if res is not None:
            _check_poses(seq, 3)
            finite(res[1])


@FUZZ
@given(
    st.data(),
    st.sampled_from(
        ["applanix/radar_poses.csv", "applanix/lidar_poses.csv", "calib/T_radar_lidar.txt"]
    ),
)
def test_boreas_pose_and_calib_files(data, name):
    """Boreas' Applanix pose files and the lidar extrinsic."""
    with workdir() as root:
        write_boreas(root, n=3, bins=16)
        f = root / name
        if name.startswith("calib"):
            f.parent.mkdir()
            text = "\n".join(" ".join(repr(float(v)) for v in row) for row in np.eye(4)) + "\n"
            f.write_bytes(data.draw(edited_text(text, sep=" ")))
        else:
            f.write_bytes(data.draw(edited_text(f.read_text())))
        seq = BoreasSequence(root)

        def read():
            return seq.poses, seq.lidar_timestamps, seq.lidar_poses, seq.lidar_scan(0)

        res = outcome("boreas pose and calib files", read, lambda p: p == f)
        if res is not None:
            _check_poses(seq, 3)
            _, lt, lp, cloud = res
            assert lp.shape == (len(lt), 3) and cloud.shape[1] == 4
            finite(lp, cloud)


@FUZZ
@given(st.data())
def test_pose_file(data):
    with workdir() as root:
        f = root / "poses_a.txt"
        poses = np.column_stack([np.arange(6.0), np.zeros(6), np.linspace(0, 1, 6)])
        np.savetxt(f, poses, header="x y yaw")
        f.write_bytes(data.draw(edited_text(f.read_text(), sep="")))
        res = outcome("pose file", lambda: load_pose_file(f), lambda p: p == f)
        if res is not None:
            assert res.ndim == 2 and res.shape[1] == 3 and len(res) > 0
            finite(res)


MAP_YAML = """image: map.png
resolution: 0.5
pixel_from_world: [[2.0, 0.0, 10.0], [0.0, -2.0, 10.0]]
occupied_value: 255
"""


@FUZZ
@given(st.data())
def test_map_yaml(data):
    with workdir() as root:
        img = np.zeros((20, 20), np.uint8)
        img[5:8, 5:15] = 255
        Image.fromarray(img, mode="L").save(root / "map.png")
        f = root / "map.yaml"
        f.write_text(MAP_YAML)
        if data.draw(st.booleans()):
            f.write_bytes(data.draw(edited_text(MAP_YAML, sep=" ")))
        else:
            image_edit(data.draw, img, root / "map.png")

        def read():
            m = load_occupancy_map(f)
            return m, m.occupied_world_points()

        res = outcome("map.yaml and image", read, lambda p: p.parent == root or p == root)
        if res is not None:
            m, pts = res
            assert m.occupied.ndim == 2 and m.occupied.dtype == bool
            assert pts.ndim == 2 and pts.shape[1] == 2
            finite(pts, m.pixel_from_world, m.resolution)


# --- prepared files --------------------------------------------------------------------------
ARRAYS = ["timestamps", "poses", "radar_sc", "lidar_sc", "frame_index", "config_json",
          "config_hash", "name", "source", "source_digest"]  # fmt: skip


@st.composite
def odd_array(draw, like: np.ndarray) -> np.ndarray:
    op = draw(st.sampled_from(["nan", "dtype", "shape", "scalar", "text", "empty", "huge"]))
    if like.ndim == 0:  # a 0-d string: another text, or an array where a string belongs
        return draw(st.sampled_from([np.array(op), np.zeros(3), np.array(7)]))
    if op == "nan" and like.dtype.kind == "f":
        out = like.copy()
        out.flat[draw(st.integers(0, like.size - 1))] = draw(st.sampled_from([np.nan, np.inf]))
        return out
    if op == "dtype":
        return like.astype(draw(st.sampled_from([np.float32, np.int8, np.uint16, np.bool_,
                                                 np.complex64, "U3"])))  # fmt: skip
    if op == "shape" and like.ndim:
        return like.reshape(-1)[: max(0, like.size - draw(st.integers(1, 3)))]
    if op == "scalar":
        return np.array(draw(st.sampled_from([0, 1.5, "x"])))
    if op == "text":
        return np.array(draw(st.sampled_from(["{}", "{", "[]", '{"rings": -1}', "null",
                                              '{"rings": 1e999}', '{"nope": 1}'])))  # fmt: skip
    if op == "huge" and like.dtype.kind in "iu":
        return np.full_like(like, np.iinfo(like.dtype).max)
    return like[:0]


@FUZZ
@given(st.data())
def test_prepared_npz(data):
    from training_util import synthetic_sessions

    with workdir() as root:
        f = root / "p.npz"
        save_prepared(f, synthetic_sessions(frames_per_session=8, sessions=1)[0])
        if data.draw(st.booleans()):
            f.write_bytes(data.draw(edited_bytes(f.read_bytes())))
        else:
            with np.load(f) as z:
                arrays = {k: z[k] for k in z.files}
            for key in data.draw(st.lists(st.sampled_from(ARRAYS), min_size=1, max_size=2)):
                if data.draw(st.integers(0, 5)) == 0:
                    arrays.pop(key, None)
                else:
                    arrays[key] = data.draw(odd_array(arrays.get(key, np.zeros(3))))
            np.savez(f, **arrays)
        res = outcome("prepared npz", lambda: load_prepared(f), lambda p: p == f)
        if res is not None:
            n = len(res.timestamps)
            shape = (n, res.config.rings, res.config.sectors)
            assert res.radar_sc.shape == res.lidar_sc.shape == shape
            assert res.radar_sc.dtype == res.lidar_sc.dtype == np.uint8
            assert res.poses.shape == (n, 3) and res.timestamps.dtype.kind in "iu"
            assert np.asarray(res.frame_index).shape == (n,)
            finite(res.poses, res.timestamps, res.frame_index)
