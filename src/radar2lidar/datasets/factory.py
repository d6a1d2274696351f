"""Layout detection and one entry point, so commands accept any supported dataset folder."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from radar2lidar.datasets.base import Sequence
from radar2lidar.datasets.occupancy_map import MapDataset
from radar2lidar.errors import DatasetError

Layout = Literal["oxford", "mulran", "boreas", "map"]

LOOKED_FOR = (
    "radar/*.png (Oxford Radar RobotCar), radar/*.png with applanix/ (Boreas), "
    "sensor_data/radar/polar/*.png (MulRan) or map.yaml (map with poses)"
)


def detect_layout(path: str | Path) -> Layout:
    """Which reader a folder needs, from the files the datasets ship (never from its name)."""
    path = Path(path)
    if not path.exists():
        raise DatasetError(path, "does not exist")
    if not path.is_dir():
        raise DatasetError(path, f"expected a dataset folder, got a file; looked for {LOOKED_FOR}")
    if (path / "map.yaml").is_file():
        return "map"
    if (path / "sensor_data" / "radar" / "polar").is_dir():
        return "mulran"
    if (path / "radar").is_dir():
        return "boreas" if (path / "applanix").is_dir() else "oxford"  # both have radar/
    entries = sorted(p.name for p in path.iterdir())
    if not entries:
        raise DatasetError(path, f"empty directory; looked for {LOOKED_FOR}")
    shown = ", ".join(entries[:8]) + (", ..." if len(entries) > 8 else "")
    raise DatasetError(path, f"unrecognised layout (found {shown}); looked for {LOOKED_FOR}")


def open_dataset(path: str | Path, **reader_options: Any) -> Sequence | MapDataset:
    """Open any supported folder; options go to the reader (e.g. pose_source="odometry")."""
    layout = detect_layout(path)
    if layout == "map":
        if reader_options:
            raise TypeError(f"map folders take no reader options, got {sorted(reader_options)}")
        return MapDataset.open(path)
    if layout == "mulran":
        from radar2lidar.datasets.mulran import MulRanSequence

        return MulRanSequence(path, **reader_options)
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
