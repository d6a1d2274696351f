"""Dataset readers behind one factory: `open_sequence(path)` detects the layout."""

from radar2lidar.datasets.base import Mount, RadarScan, Sequence

__all__ = ["Mount", "RadarScan", "Sequence"]
