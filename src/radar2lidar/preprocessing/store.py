"""The prepared-sequence store: one .npz per sequence with both sensors' scan contexts.

npz because every tool reads it (numpy, and any language with a zip and .npy reader), it needs no
extra dependency, and a whole sequence of uint8 images is small enough to load at once.

Keys:
- timestamps int64 [N] (us), poses float64 [N, 3] (x, y, yaw)
- radar_sc uint8 [N, R, S]: radar scan context in [0, 1], quantised to 0..255
- lidar_sc uint8 [N, R, S]: lidar occupancy, 0 or 1
- config_json, config_hash, source, name: 0-d unicode arrays
- frame_index int64 [N]: each row's radar frame in the source sequence (bad frames may be skipped)
- source_digest: 0-d unicode, fingerprint of the source's timestamps and poses (stale detection)
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from radar2lidar.config import RepresentationConfig
from radar2lidar.errors import DatasetError
from radar2lidar.io_utils import savez_atomic

REQUIRED_KEYS = ("timestamps", "poses", "radar_sc", "lidar_sc", "config_json", "config_hash")
# what reading a damaged or foreign .npz raises
UNREADABLE = (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error)


@dataclass
class PreparedSequence:
    name: str
    source: str
    timestamps: np.ndarray
    poses: np.ndarray
    radar_sc: np.ndarray  # uint8 [N, R, S]
    lidar_sc: np.ndarray  # uint8 [N, R, S]
    config: RepresentationConfig
    frame_index: np.ndarray | None = None  # int64 [N]; None means 0..N-1
    source_digest: str = ""

    def __post_init__(self) -> None:
        if self.frame_index is None:
            self.frame_index = np.arange(len(self.timestamps), dtype=np.int64)

    def __len__(self) -> int:
        return len(self.timestamps)

    def select(self, rows: np.ndarray, name: str) -> PreparedSequence:
        """The rows `rows` (indices) of every per-frame array, as a sequence named `name`."""
        return dataclasses.replace(
            self,
            name=name,
            timestamps=self.timestamps[rows],
            poses=self.poses[rows],
            radar_sc=self.radar_sc[rows],
            lidar_sc=self.lidar_sc[rows],
            frame_index=self.frame_index[rows],
        )

    def content_digest(self) -> str:
        """Cheap identity (settings, poses, timestamps): what was trained or evaluated on."""
        return _content_digest(self.config, self.poses, self.timestamps)

    def radar_images(self) -> np.ndarray:
        """float32 [N, R, S] in [0, 1]."""
        return self.radar_sc.astype(np.float32) / 255.0

    def lidar_images(self) -> np.ndarray:
        """float32 [N, R, S] in {0, 1}."""
        return self.lidar_sc.astype(np.float32)

    def images(self, modality: str) -> np.ndarray:
        if modality == "radar":
            return self.radar_images()
        if modality == "lidar":
            return self.lidar_images()
        raise ValueError(f"modality must be 'radar' or 'lidar', not {modality!r}")


def _content_digest(config: RepresentationConfig, poses: np.ndarray, stamps: np.ndarray) -> str:
    h = hashlib.sha256(config.digest().encode())
    h.update(np.ascontiguousarray(poses).tobytes())
    h.update(np.ascontiguousarray(stamps).tobytes())
    return h.hexdigest()[:16]


def _stored_config(data) -> RepresentationConfig:
    return RepresentationConfig.model_validate(json.loads(str(data["config_json"])))


def prepared_content_digest(path: str | Path) -> str:
    """`load_prepared(path).content_digest()` without reading the images."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return _content_digest(_stored_config(z), z["poses"], z["timestamps"])
    except UNREADABLE as e:
        raise DatasetError(Path(path), f"corrupt or not a prepared file ({e})") from e


def save_prepared(path: str | Path, seq: PreparedSequence) -> None:
    savez_atomic(
        path,
        compressed=True,
        timestamps=np.asarray(seq.timestamps, np.int64),
        poses=np.asarray(seq.poses, np.float64),
        radar_sc=np.asarray(seq.radar_sc, np.uint8),
        lidar_sc=np.asarray(seq.lidar_sc, np.uint8),
        config_json=np.array(seq.config.model_dump_json()),
        config_hash=np.array(seq.config.digest()),
        source=np.array(str(seq.source)),
        name=np.array(seq.name),
        frame_index=np.asarray(seq.frame_index, np.int64),
        source_digest=np.array(seq.source_digest),
    )


def load_prepared(path: str | Path) -> PreparedSequence:
    """Load a prepared sequence, with a clear error for anything that is not one."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(path, "no such prepared file")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in REQUIRED_KEYS if k not in z.files]
            if missing:
                raise DatasetError(path, f"not a prepared sequence: missing {missing}")
            data = {k: z[k] for k in z.files}
    except UNREADABLE as e:
        raise DatasetError(path, f"corrupt or truncated prepared file ({e})") from e
    try:
        config = _stored_config(data)
    except (ValueError, TypeError) as e:  # pydantic's ValidationError is a ValueError
        raise DatasetError(path, f"unreadable representation config ({e})") from e
    if data["timestamps"].ndim != 1:
        raise DatasetError(path, f"timestamps have shape {data['timestamps'].shape}, expected [N]")
    n = len(data["timestamps"])
    shape = (n, config.rings, config.sectors)
    for key in ("radar_sc", "lidar_sc"):
        if data[key].shape != shape:
            raise DatasetError(path, f"{key} has shape {data[key].shape}, expected {shape}")
    if data["poses"].shape != (n, 3):
        raise DatasetError(path, f"poses have shape {data['poses'].shape}, expected ({n}, 3)")
    frame_index = data.get("frame_index")
    if frame_index is not None and frame_index.shape != (n,):
        raise DatasetError(path, f"frame_index has shape {frame_index.shape}, expected ({n},)")
    kinds = {"radar_sc": "u", "lidar_sc": "u", "poses": "f", "timestamps": "iu"}
    if frame_index is not None:
        kinds["frame_index"] = "iu"
    for key, kind in kinds.items():
        if data[key].dtype.kind not in kind or (kind == "u" and data[key].dtype != np.uint8):
            want = "uint8" if kind == "u" else ("floats" if kind == "f" else "integers")
            raise DatasetError(path, f"{key} is {data[key].dtype}, expected {want}")
    if not np.isfinite(data["poses"]).all():
        raise DatasetError(path, "poses hold NaN or infinite values")
    return PreparedSequence(
        name=str(data.get("name", path.stem)),
        source=str(data.get("source", "")),
        timestamps=data["timestamps"],
        poses=data["poses"],
        radar_sc=data["radar_sc"],
        lidar_sc=data["lidar_sc"],
        config=config,
        frame_index=frame_index,
        source_digest=str(data.get("source_digest", "")),
    )
