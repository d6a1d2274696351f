"""Lidar submaps and radar/lidar scan contexts (paper Sec. 3.1-3.2)."""
