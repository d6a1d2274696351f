"""Dataset readers behind one factory: `open_dataset(path)` detects the layout."""

from radar2lidar.datasets.base import Mount, RadarScan, Sequence
from radar2lidar.datasets.factory import detect_layout, open_dataset, open_sequence
from radar2lidar.datasets.frames import Frame, ValidFrames, iter_valid_frames
from radar2lidar.datasets.mulran import MulRanSequence
from radar2lidar.datasets.occupancy_map import (
    MapDataset,
    OccupancyMap,
    load_occupancy_map,
    load_pose_file,
)
from radar2lidar.datasets.oxford import OxfordSequence

__all__ = [
    "Frame",
    "MapDataset",
    "Mount",
    "MulRanSequence",
    "OccupancyMap",
    "OxfordSequence",
    "RadarScan",
    "Sequence",
    "ValidFrames",
    "detect_layout",
    "iter_valid_frames",
    "load_occupancy_map",
    "load_pose_file",
    "open_dataset",
    "open_sequence",
]
