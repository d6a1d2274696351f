"""ROS message contents as numpy arrays: header stamps from raw bytes, radar images, point
clouds, poses and transforms. Kept apart from the bag reader so each decoder is one small,
testable function; every problem is a ValueError that the reader words with its file and topic.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from radar2lidar.datasets.base import RadarScan
from radar2lidar.datasets.fileio import MAX_POINT_M

IMAGE_SCALE = {"mono8": (np.uint8, 255.0), "mono16": (np.uint16, 65535.0)}
# sensor_msgs/PointField datatypes
POINT_FIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def header_stamps_ns(heads: Iterable[bytes], cdr: bool) -> np.ndarray:
    """int64 ns header stamps from the first 12 bytes of each serialized message, without
    deserializing it (image and cloud payloads stay unread).

    Every stamped message starts with std_msgs/Header: in ROS 1, uint32 seq then uint32 secs
    and nsecs (little-endian); in CDR, a 4-byte encapsulation header (its second byte odd for
    little-endian) then int32 sec and uint32 nanosec.
    """
    buf = np.frombuffer(b"".join(heads), np.uint8).reshape(-1, 12)
    le = np.ascontiguousarray(buf[:, 4:12]).view("<u4").astype(np.int64)
    if cdr:
        be = np.ascontiguousarray(buf[:, 4:12]).view(">u4").astype(np.int64)
        little = (buf[:, 1] & 1).astype(bool)[:, None]
        le = np.where(little, le, be)
        le[:, 0] = np.where(le[:, 0] >= 2**31, le[:, 0] - 2**32, le[:, 0])  # int32 sec
    return le[:, 0] * 1_000_000_000 + le[:, 1]


def image_power(msg: Any) -> np.ndarray:
    """A mono8 or mono16 sensor_msgs/Image as float32 [height, width] in [0, 1]."""
    enc = str(msg.encoding)
    if enc not in IMAGE_SCALE:
        raise ValueError(f"image encoding {enc!r}; expected {' or '.join(IMAGE_SCALE)}")
    dtype, scale = IMAGE_SCALE[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    size = np.dtype(dtype).itemsize
    data = np.asarray(msg.data, np.uint8)
    if h == 0 or w == 0:
        raise ValueError(f"empty {h} x {w} image")
    if step < w * size or data.size != h * step:
        raise ValueError(f"{data.size} data bytes for a {h} x {w} {enc} image with step {step}")
    rows = np.ascontiguousarray(data.reshape(h, step)[:, : w * size])
    order = ">" if msg.is_bigendian and size > 1 else "<"
    values = rows.view(np.dtype(dtype).newbyteorder(order))
    return values.astype(np.float32) / np.float32(scale)


def radar_scan(msg: Any, range_resolution: float) -> RadarScan:
    """A polar radar sensor_msgs/Image as a RadarScan, by the bag reader's conventions: row j is
    azimuth j of a clockwise turn from the radar's +x, stamped at the header. Duck-typed, so a
    live node's message (rclpy, `data` a byte array) converts as a bag's does."""
    power = image_power(msg)
    az = power.shape[0]
    stamp = msg.header.stamp
    return RadarScan(
        power=power,
        bearings=-2.0 * np.pi * np.arange(az, dtype=np.float64) / az,
        range_resolution=float(range_resolution),
        timestamp=(int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)) // 1000,
    )


def cloud_points(msg: Any) -> np.ndarray:
    """A sensor_msgs/PointCloud2 as float32 [M, 4] (x, y, z, intensity) in its own frame.

    Intensity is 0 when the cloud has none. Points without a return (NaN, as organised clouds
    mark them) are dropped; coordinates no sensor measures are refused.
    """
    fields = {f.name: f for f in msg.fields}
    missing = [n for n in ("x", "y", "z") if n not in fields]
    if missing:
        raise ValueError(f"point cloud without field(s) {', '.join(missing)}")
    order = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for name in ("x", "y", "z", "intensity"):
        f = fields.get(name)
        if f is None:
            continue
        if f.datatype not in POINT_FIELD_TYPES:
            raise ValueError(f"point field {name!r} has unknown datatype {f.datatype}")
        if name != "intensity" and POINT_FIELD_TYPES[f.datatype][0] != "f":
            raise ValueError(f"point field {name!r} is not floating point")
        names.append(name)
        formats.append(order + POINT_FIELD_TYPES[f.datatype])
        offsets.append(int(f.offset))
    h, w = int(msg.height), int(msg.width)
    point_step, row_step = int(msg.point_step), int(msg.row_step)
    data = np.asarray(msg.data, np.uint8)
    ends = [o + np.dtype(t).itemsize for o, t in zip(offsets, formats, strict=True)]
    if point_step <= 0 or max(ends) > point_step or row_step < w * point_step:
        raise ValueError(f"inconsistent point layout (point_step {point_step}, row {row_step})")
    if data.size < h * row_step:
        raise ValueError(f"{data.size} data bytes for {h} rows of {row_step} bytes")
    rows = np.ascontiguousarray(data[: h * row_step].reshape(h, row_step)[:, : w * point_step])
    dtype = np.dtype(
        {"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step}
    )
    pts = rows.reshape(-1).view(dtype)
    out = np.zeros((len(pts), 4), np.float32)
    for k, name in enumerate(names):
        out[:, k] = pts[name]
    out = out[np.isfinite(out).all(axis=1)]
    if np.abs(out[:, :3]).max(initial=0.0) > MAX_POINT_M:
        raise ValueError(f"point(s) farther than {MAX_POINT_M:g} m")
    return out


def quaternion_yaw(x: np.ndarray, y: np.ndarray, z: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Heading (rotation about +z) of unit quaternions, radians CCW."""
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def pose_xyq(msg: Any) -> tuple[float, ...]:
    """(x, y, qx, qy, qz, qw) of a nav_msgs/Odometry or geometry_msgs/PoseStamped."""
    pose = msg.pose.pose if hasattr(msg, "child_frame_id") else msg.pose
    p, q = pose.position, pose.orientation
    return (p.x, p.y, q.x, q.y, q.z, q.w)


def transform_matrix(t: Any) -> np.ndarray:
    """4x4 matrix of a geometry_msgs/Transform (child-frame points -> parent frame)."""
    q = np.array([t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w], np.float64)
    norm = np.linalg.norm(q)
    if not np.isfinite(norm) or norm < 1e-9:
        raise ValueError("transform with a zero or non-finite rotation quaternion")
    x, y, z, w = q / norm
    m = np.eye(4)
    m[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    m[:3, 3] = [t.translation.x, t.translation.y, t.translation.z]
    if not np.isfinite(m).all():
        raise ValueError("transform with a non-finite translation")
    return m
