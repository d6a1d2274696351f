"""Write simulated sessions as ROS bags (`simulate --layout rosbag1|rosbag2`), in the form the
bag reader (`datasets.rosbag`) documents, so a drive read back equals the same drive written in
the MulRan layout.

The rig is MulRan's (radar model, radar and Ouster mounts, base frame on the ground), so the
simulator produces the same scans for either layout. A session folder holds one bag:
`<session>.bag` (ROS 1), or the folder itself is the ROS 2 bag (metadata.yaml and
`<session>.db3`: SQLite storage, whose timestamp index gives the reader cheap seeks; rosbag2
metadata version 8). Topics: /radar/polar (sensor_msgs/Image mono8, azimuth rows x range
columns, frame `radar`), /lidar/points (sensor_msgs/PointCloud2 x, y, z, intensity float32 in
`base_link`), /odom (nav_msgs/Odometry, `map` -> `base_link`, ~20 Hz), /gps/fix
(sensor_msgs/NavSatFix of the base frame's origin, world (0, 0) at GEO_ORIGIN, x east, y
north) and /tf_static (`base_link` -> `radar`). Every message is stamped, and received, at its
sensor time.

Scans arrive on a writer thread (and the lidar's possibly from a second process), so each
sensor's serialized messages are spooled to their own file and merged into the bag in time
order by `finish`. The session folder itself is written atomically by the simulator
(`io_utils.atomic_directory`), so a crash never leaves a complete-looking bag.
"""

from __future__ import annotations

import heapq
import shutil
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from radar2lidar.datasets import conventions as cv
from radar2lidar.datasets.base import Mount
from radar2lidar.datasets.fileio import planar_mount
from radar2lidar.datasets.geodetic import from_enu
from radar2lidar.errors import MissingExtraError
from radar2lidar.simulation.radar_model import MULRAN_RADAR_MODEL, RadarModel

RADAR_TOPIC, LIDAR_TOPIC, TF_TOPIC = "/radar/polar", "/lidar/points", "/tf_static"
ODOM_TOPIC, GPS_TOPIC = "/odom", "/gps/fix"
VEHICLE_FRAME, RADAR_FRAME, WORLD_FRAME = "base_link", "radar", "map"
GEO_ORIGIN = (36.3700, 127.3630, 60.0)  # lat, lon, alt of world (0, 0): KAIST, a MulRan place
_RECORD = struct.Struct("<qQ")  # spool record: stamp ns, payload bytes
TF_MESSAGE_MSG = "geometry_msgs/TransformStamped[] transforms"  # not in the Noetic store


def _typestore(ros2: bool) -> Any:
    try:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    except ImportError as e:
        raise MissingExtraError("writing ROS bags", "rosbags", "ros") from e
    if ros2:
        return get_typestore(Stores.ROS2_HUMBLE)
    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg(TF_MESSAGE_MSG, "tf2_msgs/msg/TFMessage"))
    return store


def _session_name(root: Path) -> str:
    """`session_00` for the final folder and its hidden atomic twin `.session_00.<tmp>`."""
    return root.name.split(".")[1] if root.name.startswith(".") else root.name


class Rosbag1Writer:
    """A session as a ROS 1 bag (see the module docstring)."""

    layout = "rosbag1"
    ros2 = False
    radar_model: RadarModel = MULRAN_RADAR_MODEL
    base_height = 0.0  # MulRan's base frame, on the ground
    reader_offset = (0.0, 0.0)  # the bag's poses are the world frame itself
    utm_origin = None

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.store = _typestore(self.ros2)
        self.t = self.store.types
        self.lidar_to_vehicle = cv.transform_matrix(cv.MULRAN_OUSTER)
        self.radar_to_vehicle = cv.transform_matrix(cv.MULRAN_RADAR)
        self.radar_mount: Mount = planar_mount(self.radar_to_vehicle)
        self.spool = self.root / ".spool"
        self.spool.mkdir(parents=True, exist_ok=True)

    @classmethod
    def check_installed(cls) -> None:
        """MissingExtraError unless rosbags can be imported."""
        _typestore(cls.ros2)

    @property
    def lidar_mount(self) -> Mount:
        return planar_mount(self.lidar_to_vehicle)

    # --- messages ------------------------------------------------------------------------
    def _header(self, t_ns: int, frame: str) -> Any:
        stamp = self.t["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
        if self.ros2:
            return self.t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)
        return self.t["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)

    def _serialize(self, msg: Any) -> bytes:
        if self.ros2:
            return bytes(self.store.serialize_cdr(msg, msg.__msgtype__))
        return bytes(self.store.serialize_ros1(msg, msg.__msgtype__))

    def _vector(self, name: str, x: float, y: float, z: float) -> Any:
        return self.t[f"geometry_msgs/msg/{name}"](x=float(x), y=float(y), z=float(z))

    def _quaternion(self, yaw: float) -> Any:
        q = self.t["geometry_msgs/msg/Quaternion"]
        return q(x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2)))

    def _odometry(self, t_ns: int, pose: np.ndarray) -> Any:
        t = self.t
        p = t["geometry_msgs/msg/Pose"](
            position=self._vector("Point", pose[0], pose[1], 0.0),
            orientation=self._quaternion(pose[2]),
        )
        zero = self._vector("Vector3", 0, 0, 0)
        twist = t["geometry_msgs/msg/Twist"](linear=zero, angular=zero)
        return t["nav_msgs/msg/Odometry"](
            header=self._header(t_ns, WORLD_FRAME),
            child_frame_id=VEHICLE_FRAME,
            pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=p, covariance=np.zeros(36)),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
        )

    def _fix(self, t_ns: int, lat_lon_alt: np.ndarray) -> Any:
        t = self.t
        status = t["sensor_msgs/msg/NavSatStatus"](status=0, service=1)  # a fix, from GPS
        return t["sensor_msgs/msg/NavSatFix"](
            header=self._header(t_ns, VEHICLE_FRAME),
            status=status,
            latitude=float(lat_lon_alt[0]),
            longitude=float(lat_lon_alt[1]),
            altitude=float(lat_lon_alt[2]),
            position_covariance=np.zeros(9),
            position_covariance_type=0,
        )

    def _tf_static(self, t_ns: int) -> Any:
        t, m = self.t, self.radar_to_vehicle
        yaw = np.arctan2(m[1, 0], m[0, 0])  # MulRan's radar is level: its rotation is a yaw
        tf = t["geometry_msgs/msg/TransformStamped"](
            header=self._header(t_ns, VEHICLE_FRAME),
            child_frame_id=RADAR_FRAME,
            transform=t["geometry_msgs/msg/Transform"](
                translation=self._vector("Vector3", *m[:3, 3]), rotation=self._quaternion(yaw)
            ),
        )
        return t["tf2_msgs/msg/TFMessage"](transforms=[tf])

    # --- scans (writer thread; the lidar's may run in another process) ------------------
    def _spool(self, name: str, t_ns: int, msg: Any) -> None:
        data = self._serialize(msg)
        with open(self.spool / name, "ab") as f:
            f.write(_RECORD.pack(t_ns, len(data)) + data)

    def write_radar(self, ts_us: int, scan: np.ndarray) -> int:
        img = np.ascontiguousarray(scan, np.uint8)  # azimuth rows x range columns
        msg = self.t["sensor_msgs/msg/Image"](
            header=self._header(ts_us * 1000, RADAR_FRAME),
            height=img.shape[0],
            width=img.shape[1],
            encoding="mono8",
            is_bigendian=0,
            step=img.shape[1],
            data=img.reshape(-1),
        )
        self._spool("radar", ts_us * 1000, msg)
        return img.nbytes

    def write_lidar(self, ts_us: int, points_vehicle: np.ndarray) -> int:
        pts = np.ascontiguousarray(points_vehicle[:, :4], "<f4")
        field = self.t["sensor_msgs/msg/PointField"]
        fields = [
            field(name=n, offset=4 * k, datatype=7, count=1)
            for k, n in enumerate(("x", "y", "z", "intensity"))
        ]
        msg = self.t["sensor_msgs/msg/PointCloud2"](
            header=self._header(ts_us * 1000, VEHICLE_FRAME),
            height=1,
            width=len(pts),
            fields=fields,
            is_bigendian=False,
            point_step=16,
            row_step=16 * len(pts),
            data=pts.view(np.uint8).reshape(-1),
            is_dense=True,
        )
        self._spool("lidar", ts_us * 1000, msg)
        return pts.nbytes

    def _spooled(self, name: str) -> Iterator[tuple[int, bytes]]:
        path = self.spool / name
        if not path.is_file():
            return
        with open(path, "rb") as f:
            while head := f.read(_RECORD.size):
                t_ns, size = _RECORD.unpack(head)
                yield t_ns, f.read(size)

    # --- the bag -------------------------------------------------------------------------
    def finish(
        self,
        radar_ts: np.ndarray,
        radar_poses: np.ndarray,
        lidar_ts: np.ndarray,
        dense_ts: np.ndarray,
        dense_poses: np.ndarray,
    ) -> None:
        """Poses, GPS and the radar's mount from the dense ground truth, then every message in
        time order into the bag."""
        ns = [int(t) * 1000 for t in dense_ts]
        geo = from_enu(np.column_stack([dense_poses[:, :2], np.zeros(len(ns))]), GEO_ORIGIN)
        t0 = min(ns[0], int(radar_ts[0]) * 1000)
        ser = self._serialize
        streams = {
            TF_TOPIC: ("tf2_msgs/msg/TFMessage", [(t0, ser(self._tf_static(t0)))]),
            RADAR_TOPIC: ("sensor_msgs/msg/Image", self._spooled("radar")),
            LIDAR_TOPIC: ("sensor_msgs/msg/PointCloud2", self._spooled("lidar")),
            ODOM_TOPIC: (
                "nav_msgs/msg/Odometry",
                [(t, ser(self._odometry(t, p))) for t, p in zip(ns, dense_poses, strict=True)],
            ),
            GPS_TOPIC: (
                "sensor_msgs/msg/NavSatFix",
                [(t, ser(self._fix(t, g))) for t, g in zip(ns, geo, strict=True)],
            ),
        }
        self._write_bag(streams)
        shutil.rmtree(self.spool)

    def _merged(self, streams: dict, connections: dict) -> Iterator[tuple[Any, int, bytes]]:
        def tag(k: int, stream) -> Iterator[tuple[int, int, bytes]]:
            return ((t, k, data) for t, data in stream)

        tagged = [tag(k, s) for k, (_, s) in enumerate(streams.values())]
        conns = [connections[topic] for topic in streams]
        for t, k, data in heapq.merge(*tagged, key=lambda r: (r[0], r[1])):
            yield conns[k], t, data

    def _write_bag(self, streams: dict) -> None:
        from rosbags.rosbag1 import Writer

        with Writer(self.root / f"{_session_name(self.root)}.bag") as bag:
            conns = {
                topic: bag.add_connection(topic, ty, typestore=self.store)
                for topic, (ty, _) in streams.items()
            }
            for conn, t, data in self._merged(streams, conns):
                bag.write(conn, t, data)


class Rosbag2Writer(Rosbag1Writer):
    """A session as a ROS 2 bag folder (SQLite storage): the session folder is the bag."""

    layout = "rosbag2"
    ros2 = True

    def _write_bag(self, streams: dict) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        name = _session_name(self.root)
        inner = self.root / name  # rosbags creates the bag's folder itself
        with Writer(inner, version=8, storage_plugin=StoragePlugin.SQLITE3) as bag:
            conns = {
                topic: bag.add_connection(topic, ty, typestore=self.store)
                for topic, (ty, _) in streams.items()
            }
            for conn, t, data in self._merged(streams, conns):
                bag.write(conn, t, data)
        for f in inner.iterdir():  # metadata.yaml names its storage file without a folder
            f.rename(self.root / f.name)
        inner.rmdir()
