"""Radar in a lidar map as a metric pose: place, yaw, metric refinement and sequence fusion."""
