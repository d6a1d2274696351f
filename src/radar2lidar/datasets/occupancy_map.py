"""Bird's-eye occupancy maps with multi-session pose files: the lidar side of map localisation.

A map directory holds `map.yaml` (image name, metres per pixel, the affine `pixel_from_world`
and the pixel value meaning "occupied"), the map image, and `poses_*.txt` files with one
`x y yaw` line per radar frame of one drive, all in the map's world frame (x forward/up the
image, y left, yaw CCW). `[col, row] = floor(pixel_from_world @ [x, y, 1])`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import yaml
from PIL import Image, UnidentifiedImageError

from radar2lidar.errors import DatasetError
from radar2lidar.geometry import path_length

Image.MAX_IMAGE_PIXELS = 400_000_000  # maps are legitimately large (8000 x 8000 and more)


@dataclass
class OccupancyMap:
    """A boolean grid plus the affine map from world metres to its pixels."""

    occupied: np.ndarray  # bool [H, W]
    pixel_from_world: np.ndarray  # float64 [2, 3]: [col, row] = floor(M @ [x, y, 1])
    resolution: float  # metres per pixel
    path: Path

    @property
    def shape(self) -> tuple[int, int]:
        return self.occupied.shape  # type: ignore[return-value]

    @property
    def size_m(self) -> tuple[float, float]:
        """(height, width) of the map in metres."""
        h, w = self.occupied.shape
        return h * self.resolution, w * self.resolution

    def world_to_pixel(self, xy: np.ndarray) -> np.ndarray:
        """World (x, y) [N, 2] -> int64 [N, 2] (col, row); may fall outside the image."""
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        m = self.pixel_from_world
        return np.floor(xy @ m[:, :2].T + m[:, 2]).astype(np.int64)

    def pixel_to_world(self, colrow: np.ndarray) -> np.ndarray:
        """(col, row) [N, 2] -> world (x, y) of the cell centres, float64 [N, 2]."""
        colrow = np.asarray(colrow, np.float64).reshape(-1, 2)
        m = self.pixel_from_world
        return (colrow + 0.5 - m[:, 2]) @ np.linalg.inv(m[:, :2]).T

    def in_bounds(self, colrow: np.ndarray) -> np.ndarray:
        """bool [N]: which (col, row) pixels lie inside the image."""
        colrow = np.asarray(colrow).reshape(-1, 2)
        h, w = self.occupied.shape
        return (colrow[:, 0] >= 0) & (colrow[:, 0] < w) & (colrow[:, 1] >= 0) & (colrow[:, 1] < h)

    def occupied_world_points(self) -> np.ndarray:
        """World (x, y) of every occupied cell's centre, float64 [M, 2]."""
        rows, cols = np.nonzero(self.occupied)
        return self.pixel_to_world(np.column_stack([cols, rows]))


def load_occupancy_map(yaml_path: str | Path) -> OccupancyMap:
    """Read `map.yaml` (or a directory holding one) and its image, or a point-cloud map
    (`.pcd`, `.ply`, `.las`, `.laz`: `point_cloud_map`); every defect names the file."""
    yaml_path = Path(yaml_path)
    from radar2lidar.datasets.point_cloud_map import POINT_CLOUD_SUFFIXES, load_point_cloud_map

    if yaml_path.suffix.lower() in POINT_CLOUD_SUFFIXES:
        return load_point_cloud_map(yaml_path)
    if yaml_path.is_dir():
        yaml_path = yaml_path / "map.yaml"
    if not yaml_path.is_file():
        raise DatasetError(yaml_path, "map description not found")
    try:
        meta = yaml.safe_load(yaml_path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        raise DatasetError(yaml_path, f"not valid YAML ({e})") from e
    if not isinstance(meta, dict):
        raise DatasetError(yaml_path, "expected a mapping with image, resolution, pixel_from_world")
    missing = [k for k in ("image", "resolution", "pixel_from_world") if k not in meta]
    if missing:
        raise DatasetError(yaml_path, f"missing key(s): {', '.join(missing)}")
    try:
        resolution = float(meta["resolution"])
        m = np.asarray(meta["pixel_from_world"], dtype=np.float64)
        occupied_value = int(meta.get("occupied_value", 255))
    except (TypeError, ValueError) as e:
        problem = f"bad resolution, pixel_from_world or occupied_value ({e})"
        raise DatasetError(yaml_path, problem) from e
    if not (np.isfinite(resolution) and resolution > 0):
        raise DatasetError(yaml_path, f"resolution must be a positive number, got {resolution}")
    if m.shape != (2, 3) or not np.isfinite(m).all():
        raise DatasetError(yaml_path, f"pixel_from_world must be 2 x 3 finite numbers, got {m}")
    if abs(np.linalg.det(m[:, :2])) < 1e-12:
        raise DatasetError(yaml_path, "pixel_from_world is singular")
    image_path = yaml_path.parent / str(meta["image"])
    occupied = _read_map_image(image_path) == occupied_value
    return OccupancyMap(occupied, pixel_from_world=m, resolution=resolution, path=yaml_path)


def _read_map_image(path: Path) -> np.ndarray:
    if not path.is_file():
        raise DatasetError(path, "map image not found")
    try:
        with Image.open(path) as im:
            im.load()
            if im.mode not in ("L", "1", "P"):
                im = im.convert("L")
            return np.asarray(im)
    except (UnidentifiedImageError, OSError, SyntaxError, Image.DecompressionBombError) as e:
        raise DatasetError(path, f"unreadable or truncated image ({e})") from e


def load_pose_file(path: str | Path) -> np.ndarray:
    """Read `x y yaw` lines (blank lines and `#` comments allowed) -> float64 [N, 3]."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(path, "pose file not found")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise DatasetError(path, f"not a text file ({e})") from e
    rows: list[list[str]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        if len(parts) != 3:
            problem = f"line {lineno}: expected 3 values (x y yaw), got {len(parts)}"
            raise DatasetError(path, problem)
        try:
            vals = [float(p) for p in parts]
        except ValueError as e:
            raise DatasetError(path, f"line {lineno}: not a number ({e})") from e
        if not all(np.isfinite(vals)):
            raise DatasetError(path, f"line {lineno}: non-finite value in {line!r}")
        rows.append(parts)
    if not rows:
        raise DatasetError(path, "no poses in file")
    return np.asarray(rows, dtype=np.float64)


@dataclass
class MapDataset:
    """A map directory: the occupancy map (loaded on first use) and its named pose files."""

    root: Path
    pose_files: dict[str, Path] = field(default_factory=dict)
    layout: str = "map"

    @classmethod
    def open(cls, root: str | Path) -> MapDataset:
        root = Path(root)
        if not (root / "map.yaml").is_file():
            raise DatasetError(root, "not a map directory (looked for map.yaml)")
        files = sorted(root.glob("poses_*.txt"))
        return cls(root=root, pose_files={p.stem.removeprefix("poses_"): p for p in files})

    @property
    def name(self) -> str:
        return self.root.name

    @cached_property
    def map(self) -> OccupancyMap:
        return load_occupancy_map(self.root / "map.yaml")

    def poses(self, session: str) -> np.ndarray:
        """float64 [N, 3] poses of one session (the `poses_<session>.txt` stem suffix)."""
        if session not in self.pose_files:
            known = ", ".join(self.pose_files) or "none"
            raise DatasetError(self.root, f"no pose file for session {session!r} (have: {known})")
        return self._poses_cache(session)

    def _poses_cache(self, session: str) -> np.ndarray:
        cache = self.__dict__.setdefault("_pose_cache", {})
        if session not in cache:
            cache[session] = load_pose_file(self.pose_files[session])
        return cache[session]

    def summary(self) -> dict[str, object]:
        """What `radar2lidar info` prints for a map directory."""
        meta = yaml.safe_load((self.root / "map.yaml").read_text(encoding="utf-8")) or {}
        size = _image_size(self.root / str(meta.get("image", "map.png")))
        res = float(meta.get("resolution", 0.0) or 0.0)
        sessions = {}
        for name in self.pose_files:
            p = self.poses(name)
            sessions[name] = {"frames": len(p), "length_km": path_length(p) / 1000.0}
        return {
            "layout": self.layout,
            "path": str(self.root),
            "map_pixels": size,  # (width, height)
            "resolution_m": res,
            "map_size_m": (size[0] * res, size[1] * res),
            "sessions": sessions,
        }


def _image_size(path: Path) -> tuple[int, int]:
    """(width, height) from the image header, without decoding the pixels."""
    try:
        with Image.open(path) as im:
            return im.size
    except (UnidentifiedImageError, OSError, Image.DecompressionBombError) as e:
        raise DatasetError(path, f"map image missing or unreadable ({e})") from e
