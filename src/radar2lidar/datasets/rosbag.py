"""ROS bag reader: a ROS 1 `.bag`, or a ROS 2 bag (a `.db3` or `.mcap` file, or its folder with
metadata.yaml), read like a dataset folder. Needs the `ros` extra (the pure-Python `rosbags`).

Messages, found by type (`radar_topic=`, `lidar_topic=`, `pose_topic=` or `gps_topic=` picks
one when a bag has several topics of a type):
- radar: sensor_msgs/Image, mono8 or mono16 (scaled to [0, 1]); row j is azimuth j of H rows
  spread uniformly over one clockwise turn (Navtech, as the MulRan reader reads it), so its
  bearing is -2 pi j / H: the first row looks along the radar's +x. Columns are range bins of
  `range_resolution` metres (an Image cannot carry it; default MulRan's CIR204, 0.0595 m).
- lidar: sensor_msgs/PointCloud2 with float x, y, z and intensity if present (else 0).
- poses: nav_msgs/Odometry or geometry_msgs/PoseStamped, the vehicle's pose (yaw from the
  quaternion), interpolated to the radar and lidar stamps; `utm_origin` is subtracted if given.
- GPS (optional): sensor_msgs/NavSatFix, by `gps_track`.
- /tf_static (tf2_msgs/TFMessage): where each sensor's `header.frame_id` sits on the vehicle
  frame `vehicle_frame` (default base_link). A sensor frame /tf_static does not name is taken
  to be the vehicle frame itself.

Every time is the message's header stamp (when the sensor measured), never the bag's receive
time; a topic's header stamps must increase in bag order. Each topic is indexed once and each
scan read when asked for (`rosbag_access`): reading a drive costs less than reading it from its
MulRan folder (benchmarks/bench_rosbag.py), as no PNG is decoded.
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

import numpy as np

from radar2lidar.datasets import conventions as cv
from radar2lidar.datasets import ros_messages as rm
from radar2lidar.datasets.base import Mount, RadarScan, Sequence
from radar2lidar.datasets.fileio import planar_mount, transform_cloud, within_pose_span
from radar2lidar.datasets.rosbag_access import BagFile
from radar2lidar.errors import DatasetError
from radar2lidar.geometry import interpolate_poses

ROS2_SUFFIXES = (".db3", ".mcap")
RADAR_TYPES = ("sensor_msgs/msg/Image",)
LIDAR_TYPES = ("sensor_msgs/msg/PointCloud2",)
POSE_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped")
GPS_TYPES = ("sensor_msgs/msg/NavSatFix",)
TF_STATIC = "/tf_static"


def is_rosbag(path: Path) -> bool:
    """A bag file, a rosbag2 folder (metadata.yaml) or a folder holding one ROS 1 bag."""
    if path.is_file():
        return path.suffix in (".bag", *ROS2_SUFFIXES)
    return path.is_dir() and (
        (path / "metadata.yaml").is_file() or len(list(path.glob("*.bag"))) == 1
    )


class RosbagSequence(Sequence):
    """One drive recorded as a ROS bag. See the module docstring for the conventions."""

    lidar_without_pose: int = 0

    def __init__(
        self,
        root: str | Path,
        *,
        radar_topic: str | None = None,
        lidar_topic: str | None = None,
        pose_topic: str | None = None,
        gps_topic: str | None = None,
        range_resolution: float = cv.MULRAN_RANGE_RESOLUTION,
        vehicle_frame: str = "base_link",
        utm_origin: tuple[float, float] | None = None,
    ):
        super().__init__(root)
        if not range_resolution > 0:
            raise ValueError(f"range_resolution must be positive, got {range_resolution}")
        self.range_resolution = float(range_resolution)
        self.vehicle_frame = vehicle_frame
        self.utm_origin = utm_origin
        self.bag_path = _bag_path(self.root)
        self.layout = "rosbag1" if self.bag_path.suffix == ".bag" else "rosbag2"
        self.bag = BagFile(self.bag_path)
        self.radar_topic = self.bag.choose("radar", RADAR_TYPES, radar_topic, required=True)
        self.lidar_topic = self.bag.choose("lidar", LIDAR_TYPES, lidar_topic)
        self.pose_topic = self.bag.choose("pose", POSE_TYPES, pose_topic)
        self.gps_topic = self.bag.choose("GPS", GPS_TYPES, gps_topic)

    @property
    def name(self) -> str:
        return self.root.stem if self.root.is_file() else self.root.name

    @property
    def topic_types(self) -> dict[str, str]:
        """Every topic of the bag and its message type."""
        return self.bag.topic_types

    # --- frames and mounts ---------------------------------------------------------------
    @cached_property
    def _static_transforms(self) -> dict[str, tuple[str, np.ndarray]]:
        """child frame -> (parent frame, 4x4 child-to-parent), from /tf_static."""
        if not self.topic_types.get(TF_STATIC, "").endswith("/TFMessage"):
            return {}
        out = {}
        for msg in self.bag.index(TF_STATIC, decode=True, stamped=False).decoded:
            for tf in msg.transforms:
                try:
                    matrix = rm.transform_matrix(tf.transform)
                except ValueError as e:
                    raise self.bag.error(TF_STATIC, f"{tf.child_frame_id}: {e}") from None
                out[tf.child_frame_id.lstrip("/")] = (tf.header.frame_id.lstrip("/"), matrix)
        return out

    def sensor_to_vehicle(self, topic: str, frame: str) -> np.ndarray | None:
        """4x4 transform of a sensor frame into the vehicle frame, None when they coincide."""
        frame, tree = frame.lstrip("/"), self._static_transforms
        if frame == self.vehicle_frame or frame not in tree:
            return None
        m, seen = np.eye(4), set()
        while frame != self.vehicle_frame:
            if frame not in tree or frame in seen:
                problem = f"/tf_static does not link frame {frame!r} to the vehicle frame "
                raise self.bag.error(topic, problem + repr(self.vehicle_frame))
            seen.add(frame)
            frame, step = tree[frame]
            m = step @ m
        return m

    @cached_property
    def radar_mount(self) -> Mount:  # type: ignore[override]
        frame = self.bag.message(self.radar_topic, 0).header.frame_id
        m = self.sensor_to_vehicle(self.radar_topic, frame)
        return Mount() if m is None else planar_mount(m)

    # --- radar ---------------------------------------------------------------------------
    @cached_property
    def timestamps(self) -> np.ndarray:
        return self.bag.index(self.radar_topic).stamp_ns // 1000

    def radar(self, i: int) -> RadarScan:
        msg = self.bag.message(self.radar_topic, i)
        try:
            return rm.radar_scan(msg, self.range_resolution)
        except ValueError as e:
            raise self.bag.error(self.radar_topic, f"message {i}: {e}") from None

    # --- poses ---------------------------------------------------------------------------
    @cached_property
    def _timed_poses(self) -> tuple[np.ndarray, np.ndarray]:
        topic = self.pose_topic
        if topic is None:
            raise self.bag.error(None, f"no pose topic ({' or '.join(POSE_TYPES)})")
        idx = self.bag.index(topic, decode=True)
        v = np.array([rm.pose_xyq(m) for m in idx.decoded], np.float64)
        if not np.isfinite(v).all():
            k = int(np.argmax(~np.isfinite(v).all(axis=1)))
            raise self.bag.error(topic, f"message {k}: non-finite pose")
        if self.utm_origin is not None:
            v[:, :2] -= np.asarray(self.utm_origin, np.float64)
        yaw = rm.quaternion_yaw(v[:, 2], v[:, 3], v[:, 4], v[:, 5])
        return idx.stamp_ns // 1000, np.column_stack([v[:, 0], v[:, 1], yaw])

    @cached_property
    def poses(self) -> np.ndarray:
        times, poses = self._timed_poses
        outside = (self.timestamps < times[0]) | (self.timestamps > times[-1])
        if outside.any():
            problem = f"{int(outside.sum())} radar frame(s) lie outside the pose span "
            raise self.bag.error(self.pose_topic, problem + f"{times[0]}..{times[-1]} us")
        return interpolate_poses(times, poses, self.timestamps)

    def summary(self) -> dict[str, object]:
        out = super().summary()
        if self.pose_topic is not None:
            out["pose_source"] = f"{self.pose_topic} ({self.topic_types[self.pose_topic]})"
        if self.lidar_without_pose:
            out["lidar_without_pose_frames"] = self.lidar_without_pose
        return out

    # --- lidar ---------------------------------------------------------------------------
    @cached_property
    def _lidar_rows(self) -> np.ndarray:
        """Indices of the lidar messages that the poses cover (others cannot be placed;
        counted in `lidar_without_pose`). Unfiltered when the poses are unreadable."""
        if self.lidar_topic is None:
            return np.zeros(0, np.int64)
        stamps = self.bag.index(self.lidar_topic).stamp_ns // 1000
        try:
            times, _ = self._timed_poses
        except DatasetError:
            return np.arange(len(stamps))
        keep = within_pose_span(stamps, times)
        self.lidar_without_pose = int((~keep).sum())
        return np.nonzero(keep)[0]

    @property
    def lidar_timestamps(self) -> np.ndarray:
        if self.lidar_topic is None:
            return np.zeros(0, np.int64)
        return self.bag.index(self.lidar_topic).stamp_ns[self._lidar_rows] // 1000

    @cached_property
    def lidar_poses(self) -> np.ndarray:
        times, poses = self._timed_poses
        return interpolate_poses(times, poses, self.lidar_timestamps)

    def lidar_scan(self, k: int) -> np.ndarray:
        if self.lidar_topic is None:
            raise IndexError(f"{self.root}: this sequence has no lidar")
        topic, j = self.lidar_topic, int(self._lidar_rows[k])
        msg = self.bag.message(topic, j)
        try:
            points = rm.cloud_points(msg)
        except ValueError as e:
            raise self.bag.error(topic, f"message {j}: {e}") from None
        m = self.sensor_to_vehicle(topic, msg.header.frame_id)
        return points if m is None else transform_cloud(points, m)

    # --- GPS -----------------------------------------------------------------------------
    def gps_track(self) -> tuple[np.ndarray, np.ndarray]:
        """(microsecond stamps [N], points [N, 2]) of the fixes, x north and y west in metres
        from the first fix (the axes of `gps.read_utm_track`, on a local plane); fixes with
        status NO_FIX are skipped."""
        from radar2lidar.datasets.geodetic import to_enu

        if self.gps_topic is None:
            raise self.bag.error(None, f"no GPS topic ({' or '.join(GPS_TYPES)})")
        idx = self.bag.index(self.gps_topic, decode=True)
        fix = [(m.latitude, m.longitude, m.altitude, m.status.status) for m in idx.decoded]
        fix = np.array(fix, np.float64)
        keep = (fix[:, 3] >= 0) & np.isfinite(fix[:, :2]).all(axis=1)
        fix[~np.isfinite(fix[:, 2]), 2] = 0.0  # altitude unknown: the plane does not need it
        t, fix = idx.stamp_ns[keep] // 1000, fix[keep]
        if len(t) < 3:
            raise self.bag.error(self.gps_topic, f"a track needs 3 or more fixes, found {len(t)}")
        enu = to_enu(fix[:, 0], fix[:, 1], fix[:, 2], tuple(fix[0, :3]))
        return t, np.column_stack([enu[:, 1], -enu[:, 0]])


def _bag_path(root: Path) -> Path:
    """The bag inside `root`: itself (a bag file or rosbag2 folder), or a folder's one .bag."""
    if not root.exists():
        raise DatasetError(root, "does not exist")
    if root.is_dir() and not (root / "metadata.yaml").is_file():
        bags = sorted(root.glob("*.bag"))
        if len(bags) == 1:
            return bags[0]
    if is_rosbag(root):
        return root
    raise DatasetError(root, "not a ROS bag (.bag, .db3, .mcap, or a folder with metadata.yaml)")
