"""Layout detection and one entry point, so commands accept any supported dataset folder (or
ROS bag)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from radar2lidar.datasets.base import Sequence
from radar2lidar.datasets.occupancy_map import MapDataset
from radar2lidar.errors import DatasetError

Layout = Literal["oxford", "mulran", "boreas", "map", "rosbag1", "rosbag2"]

LOOKED_FOR = (
    "radar/*.png (Oxford Radar RobotCar), radar/*.png with applanix/ (Boreas), "
    "sensor_data/radar/polar/*.png (MulRan), map.yaml (map with poses), a ROS 1 .bag (or a "
    "folder holding one) or a ROS 2 bag (.db3, .mcap, or a folder with metadata.yaml)"
)
ROSBAG_SUFFIXES = {".bag": "rosbag1", ".db3": "rosbag2", ".mcap": "rosbag2"}


def detect_layout(path: str | Path) -> Layout:
    """Which reader a folder needs, from the files the datasets ship (never from a folder's
    name; a bag file by its suffix, as ROS names them)."""
    path = Path(path)
    if not path.exists():
        raise DatasetError(path, "does not exist")
    if not path.is_dir():
        if path.suffix in ROSBAG_SUFFIXES:
            return ROSBAG_SUFFIXES[path.suffix]  # type: ignore[return-value]
        raise DatasetError(
            path, f"expected a dataset folder or a bag, got a file; looked for {LOOKED_FOR}"
        )
    if (path / "map.yaml").is_file():
        return "map"
    if (path / "metadata.yaml").is_file():
        return "rosbag2"
    if (path / "sensor_data" / "radar" / "polar").is_dir():
        return "mulran"
    if (path / "radar").is_dir():
        return "boreas" if (path / "applanix").is_dir() else "oxford"  # both have radar/
    if len(list(path.glob("*.bag"))) == 1:
        return "rosbag1"
    entries = sorted(p.name for p in path.iterdir())
    if not entries:
        raise DatasetError(path, f"empty directory; looked for {LOOKED_FOR}")
    shown = ", ".join(entries[:8]) + (", ..." if len(entries) > 8 else "")
    raise DatasetError(path, f"unrecognised layout (found {shown}); looked for {LOOKED_FOR}")


def open_dataset(path: str | Path, **reader_options: Any) -> Sequence | MapDataset:
    """Open any supported folder or bag; options go to the reader (e.g. pose_source="odometry",
    radar_topic="/radar/polar")."""
    layout = detect_layout(path)
    if layout == "map":
        if reader_options:
            raise TypeError(f"map folders take no reader options, got {sorted(reader_options)}")
        return MapDataset.open(path)
    if layout == "mulran":
        from radar2lidar.datasets.mulran import MulRanSequence

        return MulRanSequence(path, **reader_options)
    if layout in ("rosbag1", "rosbag2"):
        from radar2lidar.datasets.rosbag import RosbagSequence

        return RosbagSequence(path, **reader_options)
    if layout == "boreas":
        from radar2lidar.datasets.boreas import BoreasSequence

        return BoreasSequence(path, **reader_options)
    from radar2lidar.datasets.oxford import OxfordSequence

    return OxfordSequence(path, **reader_options)


def open_sequence(path: str | Path, **reader_options: Any) -> Sequence:
    """Like open_dataset, but the folder must hold sensor data (not just a map)."""
    ds = open_dataset(path, **reader_options)
    if not isinstance(ds, Sequence):
        raise DatasetError(path, "this is a map with poses, not a sensor recording")
    return ds
