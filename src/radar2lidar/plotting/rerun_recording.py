"""`localize --rerun`: the run as a Rerun recording (`pip install 'radar2lidar[viewer]'`), to
scrub through scan by scan where the figures show one.

Static, in the world frame (z up): the map's occupied cells and the database route. On the
`scan` timeline (and `time`, the scans' stamps): each estimate, green when accepted and red
when not, the truth when known, the scan's radar detections drawn at its estimate, and the
scan's radar polar image beside the chosen place's lidar image, with the score.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.colors import to_rgb

from radar2lidar.errors import ConfigError
from radar2lidar.geometry import transform_points
from radar2lidar.plotting.common import BAD, GOOD, GREY
from radar2lidar.plotting.localization import map_points


def _rgb(colour: str) -> tuple[int, ...]:
    """A figure colour as the 8-bit RGB Rerun takes, so both views colour alike."""
    return tuple(round(255 * c) for c in to_rgb(colour))


def _xyz(xy: np.ndarray) -> np.ndarray:
    return np.column_stack([np.asarray(xy, np.float32)[:, :2], np.zeros(len(xy), np.float32)])


def require_rerun(path: Path):
    """The rerun module, or one error naming the recording and the extra that installs it."""
    try:
        import rerun
    except ImportError as e:
        raise ConfigError(
            f"{path}: writing a Rerun recording needs rerun-sdk: pip install 'radar2lidar[viewer]'"
        ) from e
    if path.suffix != ".rrd":
        raise ConfigError(f"{path}: a Rerun recording is an .rrd file")
    return rerun


def write_recording(
    path: Path,
    db,
    poses: np.ndarray,
    accepted: np.ndarray,
    score: np.ndarray,
    chosen: np.ndarray,
    truth: np.ndarray | None,
    timestamps: np.ndarray,
    radar_images: np.ndarray,
    detections: list[np.ndarray],
) -> Path:
    """Write the recording to `path` (.rrd), atomically."""
    rr = require_rerun(path)
    tmp = path.with_name(f".{path.name}.partial")
    rec = rr.RecordingStream("radar2lidar_localize")
    rec.save(tmp)
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    route = db.prepared.poses
    if db.occupancy is not None:
        lo, hi = route[:, :2].min(axis=0) - 100, route[:, :2].max(axis=0) + 100
        cells = map_points(db.occupancy, lo, hi)
        rec.log("world/map", rr.Points3D(_xyz(cells), colors=(68, 68, 68), radii=0.1), static=True)
    rec.log("world/route", rr.LineStrips3D([_xyz(route)], colors=_rgb(GREY)), static=True)
    lidar = db.prepared.lidar_sc
    for i in range(len(poses)):
        rec.set_time("scan", sequence=i)
        rec.set_time("time", timestamp=np.datetime64(int(timestamps[i]), "us"))
        colour = _rgb(GOOD if accepted[i] else BAD)
        rec.log("world/estimate", rr.Points3D(_xyz(poses[i : i + 1]), colors=colour, radii=1.5))
        world = transform_points(poses[i], detections[i])
        rec.log("world/detections", rr.Points3D(_xyz(world), colors=_rgb(BAD), radii=0.3))
        if truth is not None:
            rec.log("world/truth", rr.Points3D(_xyz(truth[i : i + 1]), colors=(0, 0, 0), radii=1))
        rec.log("images/radar", rr.Image(radar_images[i]))
        rec.log("images/lidar_of_chosen_place", rr.Image(lidar[chosen[i]] * np.uint8(255)))
        rec.log("score", rr.Scalars(float(score[i])))
    rec.flush()
    rec.disconnect()
    os.replace(tmp, path)
    return path
