"""radar2lidar: heterogeneous radar-to-lidar place recognition by joint learning."""

__version__ = "0.1.0"
