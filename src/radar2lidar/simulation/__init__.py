"""Multi-session radar and lidar simulation written in the real datasets' layouts."""
