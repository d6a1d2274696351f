"""Train/test splits of prepared sequences, so no evaluated place is ever seen in training."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from radar2lidar.errors import DatasetError
from radar2lidar.preprocessing.store import PreparedSequence, load_prepared, save_prepared


def subset(seq: PreparedSequence, keep: np.ndarray, suffix: str) -> PreparedSequence:
    """The frames of `seq` selected by a boolean mask or index array, renamed with `suffix`."""
    keep = np.asarray(keep)
    if keep.dtype == bool:
        keep = np.flatnonzero(keep)
    if len(keep) == 0:
        raise DatasetError(seq.source or seq.name, f"split '{suffix}' selects no frames")
    return seq.select(keep, f"{seq.name}_{suffix}")


def region_masks(
    poses: list[np.ndarray], train_fraction: float, gap: float
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Split every session along the drive's longest extent into (train, test) masks.

    The cut is placed so that `train_fraction` of all frames fall before it; test frames start
    `gap` metres beyond it, so train and test places never overlap.
    """
    allxy = np.concatenate([p[:, :2] for p in poses])
    centred = allxy - allxy.mean(axis=0)
    axis = np.linalg.svd(centred, full_matrices=False)[2][0]  # principal direction
    cut = np.quantile(centred @ axis, train_fraction)
    masks = []
    for p in poses:
        s = (p[:, :2] - allxy.mean(axis=0)) @ axis
        masks.append((s < cut, s > cut + gap))
    return masks


def split_by_region(
    prepared: list[Path], out_dir: Path, train_fraction: float = 0.5, gap: float = 30.0
) -> tuple[list[Path], list[Path]]:
    """Write `<name>_train.npz` and `<name>_test.npz` for each prepared session."""
    seqs = [load_prepared(p) for p in prepared]
    train_paths, test_paths = [], []
    for seq, (train, test) in zip(
        seqs, region_masks([s.poses for s in seqs], train_fraction, gap), strict=True
    ):
        for mask, kind, paths in ((train, "train", train_paths), (test, "test", test_paths)):
            part = subset(seq, mask, kind)
            path = Path(out_dir) / f"{part.name}.npz"
            save_prepared(path, part)
            paths.append(path)
    return train_paths, test_paths


def matching_stretch(
    reference: np.ndarray, other: np.ndarray, reference_keep: np.ndarray, radius: float
) -> np.ndarray:
    """Mask of `other`'s frames whose nearest `reference` frame is kept and within `radius`."""
    dist, idx = cKDTree(reference[:, :2]).query(other[:, :2])
    return (dist <= radius) & np.asarray(reference_keep)[idx]
