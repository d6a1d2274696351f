"""Tiny ROS bags built message by message with rosbags, independently of the simulator's bag
writer, so the reader tests check it against the message definitions themselves."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

T0_NS = 1_700_000_000_000_000_000
PERIOD_NS = 250_000_000
AZ, BINS = 16, 24
XYZI = ("x", "y", "z", "intensity")


class Bag:
    """Messages for one format; `write` puts {topic: [(t_ns, msg), ...]} into a bag."""

    def __init__(self, ros2: bool):
        self.ros2 = ros2
        self.store = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
        if not ros2:
            types = get_types_from_msg(
                "geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"
            )
            self.store.register(types)
        self.t = self.store.types

    def header(self, t_ns: int, frame: str) -> Any:
        stamp = self.t["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
        extra = {} if self.ros2 else {"seq": 0}
        return self.t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame, **extra)

    def image(self, t_ns: int, img: np.ndarray, encoding: str = "mono8", big=False) -> Any:
        data = np.ascontiguousarray(img, (">" if big else "<") + img.dtype.str[1:])
        return self.t["sensor_msgs/msg/Image"](
            header=self.header(t_ns, "radar"), height=img.shape[0], width=img.shape[1],
            encoding=encoding, is_bigendian=int(big), step=img.shape[1] * img.itemsize,
            data=data.view(np.uint8).reshape(-1),
        )  # fmt: skip

    def cloud(self, t_ns: int, pts: np.ndarray, names=XYZI, frame: str = "base_link") -> Any:
        field = self.t["sensor_msgs/msg/PointField"]
        pts = np.ascontiguousarray(pts[:, : len(names)], "<f4")
        fields = [field(name=n, offset=4 * k, datatype=7, count=1) for k, n in enumerate(names)]
        step = 4 * len(names)
        return self.t["sensor_msgs/msg/PointCloud2"](
            header=self.header(t_ns, frame), height=1, width=len(pts), fields=fields,
            is_bigendian=False, point_step=step, row_step=step * len(pts),
            data=pts.view(np.uint8).reshape(-1), is_dense=False,
        )  # fmt: skip

    def _pose(self, x: float, y: float, yaw: float) -> Any:
        t = self.t
        return t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2))
            ),
        )

    def odometry(self, t_ns: int, x: float, y: float, yaw: float) -> Any:
        t = self.t
        v = t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        return t["nav_msgs/msg/Odometry"](
            header=self.header(t_ns, "map"), child_frame_id="base_link",
            pose=t["geometry_msgs/msg/PoseWithCovariance"](
                pose=self._pose(x, y, yaw), covariance=np.zeros(36)),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](
                twist=t["geometry_msgs/msg/Twist"](linear=v, angular=v), covariance=np.zeros(36)),
        )  # fmt: skip

    def pose_stamped(self, t_ns: int, x: float, y: float, yaw: float) -> Any:
        return self.t["geometry_msgs/msg/PoseStamped"](
            header=self.header(t_ns, "map"), pose=self._pose(x, y, yaw)
        )

    def fix(self, t_ns: int, lat: float, lon: float, status: int = 0) -> Any:
        t = self.t
        return t["sensor_msgs/msg/NavSatFix"](
            header=self.header(t_ns, "gps"),
            status=t["sensor_msgs/msg/NavSatStatus"](status=status, service=1),
            latitude=lat, longitude=lon, altitude=50.0, position_covariance=np.zeros(9),
            position_covariance_type=0,
        )  # fmt: skip

    def tf_static(self, t_ns: int, child: str, x: float, y: float, z: float, yaw: float) -> Any:
        t = self.t
        tf = t["geometry_msgs/msg/TransformStamped"](
            header=self.header(t_ns, "base_link"), child_frame_id=child,
            transform=t["geometry_msgs/msg/Transform"](
                translation=t["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
                rotation=self._pose(0, 0, yaw).orientation),
        )  # fmt: skip
        return t["tf2_msgs/msg/TFMessage"](transforms=[tf])

    def write(self, path: Path, topics: dict[str, list[tuple[int, Any]]], mcap=False) -> Path:
        ser = self.store.serialize_cdr if self.ros2 else self.store.serialize_ros1
        storage = StoragePlugin.MCAP if mcap else StoragePlugin.SQLITE3
        bag = Writer2(path, version=8, storage_plugin=storage) if self.ros2 else Writer1(path)
        with bag:
            for topic, msgs in topics.items():
                conn = bag.add_connection(topic, msgs[0][1].__msgtype__, typestore=self.store)
                for t_ns, msg in msgs:
                    bag.write(conn, t_ns, ser(msg, msg.__msgtype__))
        return path


def radar_images(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(1, 255, (AZ, BINS), dtype=np.uint8) for _ in range(n)]


def drive_topics(bag: Bag, n: int = 3, radar_topic: str = "/radar") -> dict[str, list]:
    """n radar scans, n lidar scans 10 ms later, 10 Hz odometry driving +x at 4 m/s from 1 s
    before to 1 s after, GPS fixes, and the radar mounted 1 m forward, 2 m up."""
    t = T0_NS + PERIOD_NS * np.arange(n, dtype=np.int64)
    pt = np.arange(t[0] - 10**9, t[-1] + 10**9, 10**8)
    pts = np.array([[1, 0, 0, 5], [0, 2, 0, 6], [np.nan, 0, 0, 1]], np.float32)
    images = zip(t, radar_images(n), strict=True)
    return {
        radar_topic: [(int(s), bag.image(int(s), img)) for s, img in images],
        "/points": [(int(s) + 10**7, bag.cloud(int(s) + 10**7, pts)) for s in t],
        "/odom": [(int(s), bag.odometry(int(s), 4.0 * (s - t[0]) / 1e9, 0.0, 0.1)) for s in pt],
        "/fix": [(int(s), bag.fix(int(s), 36.0 + 1e-5 * k, 127.0)) for k, s in enumerate(pt)],
        "/tf_static": [(int(pt[0]), bag.tf_static(int(pt[0]), "radar", 1.0, 0.0, 2.0, 0.0))],
    }


def bag_path(root: Path, ros2: bool) -> Path:
    return root / ("drive" if ros2 else "drive.bag")
