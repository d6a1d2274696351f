"""Multi-session radar and lidar simulation written in the real datasets' layouts."""

from radar2lidar.simulation.api import simulate

__all__ = ["simulate"]
