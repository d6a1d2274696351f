"""GPS / INS tracks in UTM (Oxford's `gps/gps.csv` and `gps/ins.csv`, or any CSV with the same
`timestamp`, `northing` and `easting` columns), or a ROS bag's NavSatFix fixes, as times and
planar points in our convention."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from radar2lidar.datasets.fileio import check_increasing, read_csv_table, to_float64, to_int64
from radar2lidar.errors import DatasetError

TRACK_COLUMNS = ("timestamp", "northing", "easting")


def read_utm_track(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(microsecond timestamps [N], points [N, 2]) with x = northing and y = -easting: x north,
    y west (to the left of north), the right-handed frame the Oxford reader puts INS poses in.
    A ROS bag gives its NavSatFix topic on a plane with these axes, from its first fix
    (`RosbagSequence.gps_track`)."""
    from radar2lidar.datasets.rosbag import RosbagSequence, is_rosbag

    path = Path(path)
    if is_rosbag(path):
        return RosbagSequence(path).gps_track()
    header, rows = read_csv_table(path, TRACK_COLUMNS)
    col = {name: rows[:, header.index(name)] for name in TRACK_COLUMNS}
    t = to_int64(path, col["timestamp"], "timestamp")
    north = to_float64(path, col["northing"], "northing")
    east = to_float64(path, col["easting"], "easting")
    check_increasing(path, t, "timestamps")
    if len(t) < 3:
        raise DatasetError(path, f"a track needs 3 or more fixes, found {len(t)}")
    return t, np.column_stack([north, -east])


def fit_track(path: Path, track_xy: np.ndarray, reference_xy: np.ndarray, **options):
    """`alignment.align_track` for the track read from `path`: a track that cannot be fitted
    (too short, standing still) is an error that names the file."""
    from radar2lidar.alignment import align_track

    try:
        return align_track(track_xy, reference_xy, **options)
    except ValueError as e:
        raise DatasetError(path, f"cannot be aligned: {e}") from e
