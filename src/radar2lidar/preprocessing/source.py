"""The source dataset behind a prepared file: opened, checked, fingerprinted, and used again to
rebuild what the prepared file does not store (the submaps, for inspection)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from radar2lidar.datasets.base import Sequence
from radar2lidar.errors import DatasetError, Radar2LidarError
from radar2lidar.fingerprint import array_digest
from radar2lidar.preprocessing.store import PreparedSequence
from radar2lidar.preprocessing.submaps import SubmapAccumulator, plan_submaps


def open_dataset_default(path: Path) -> Sequence:
    """The readers' factory, imported late so preprocessing does not depend on every reader."""
    from radar2lidar.datasets.factory import open_sequence

    return open_sequence(path)


def validate_sequence(seq: Sequence) -> None:
    """Fail early, naming the dataset, on what would otherwise break deep inside a worker."""
    t = np.asarray(seq.timestamps)
    if len(t) == 0:
        raise DatasetError(seq.root, "has no radar frames")
    poses = np.asarray(seq.poses)
    if poses.size == 0:
        raise DatasetError(seq.root, "has no poses; submaps and evaluation need ground truth")
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise DatasetError(seq.root, f"poses have shape {poses.shape}, expected ({len(t)}, 3)")
    if len(poses) < len(t):
        raise DatasetError(
            seq.root, f"the pose file is shorter than the scans: {len(poses)} poses, {len(t)} scans"
        )
    if len(poses) != len(t):
        raise DatasetError(seq.root, f"{len(poses)} poses for {len(t)} radar scans")
    if not np.isfinite(poses).all():
        raise DatasetError(seq.root, "poses contain NaN or infinite values")
    if np.any(np.diff(t) <= 0):
        raise DatasetError(seq.root, "radar timestamps are not strictly increasing")


def sequence_fingerprint(seq: Sequence) -> str:
    """Hash of what decides the prepared content besides the config: times, poses, mount."""
    return array_digest(
        seq.timestamps, seq.poses, seq.lidar_timestamps, seq.lidar_poses,
        extra=repr(seq.radar_mount),
    )  # fmt: skip


def recompute_submap(prepared: PreparedSequence, row: int) -> tuple[np.ndarray | None, str]:
    """The row's lidar submap (radar frame) from the source dataset, or None and the reason."""
    source = Path(prepared.source) if prepared.source else None
    if source is None or not source.exists():
        return None, f"source {source} not found"
    try:
        seq = open_dataset_default(source)
        if prepared.source_digest and sequence_fingerprint(seq) != prepared.source_digest:
            return None, f"source {source} changed since it was prepared"
        i = int(prepared.frame_index[row])  # type: ignore[index]
        plan = plan_submaps(seq, prepared.config)
        return SubmapAccumulator(seq, prepared.config, plan, [i]).submap(i), ""
    except Radar2LidarError as e:
        return None, f"source unreadable ({e})"
