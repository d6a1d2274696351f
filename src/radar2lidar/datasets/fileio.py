"""Low-level file readers shared by the dataset readers; every defect becomes a DatasetError.

Kept apart from the readers so that Oxford and MulRan check PNGs, point files and CSV indexes in
exactly the same way, and so that their error messages read the same.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from radar2lidar.datasets.base import Mount, RadarScan
from radar2lidar.datasets.conventions import NAVTECH_AZIMUTHS, navtech_bearings
from radar2lidar.errors import DatasetError

MAX_POINT_M = 1e5
NAVTECH_METADATA_COLUMNS = 11  # int64 timestamp, uint16 encoder, valid flag (Oxford, Boreas)
MAX_PIXELS = 20_000_000  # 13x a full Oxford scan: a larger header is refused before decoding


def file_stamps(folder: Path, suffix: str) -> np.ndarray:
    """Sorted int64 timestamps of the `<digits><suffix>` files in `folder` (other names are
    not scans and are skipped)."""
    names = (int(p.stem) for p in folder.glob(f"*{suffix}") if p.stem.isdigit())
    return np.array(sorted(names), dtype=np.int64)


def read_gray_png(path: Path) -> np.ndarray:
    """An 8-bit greyscale PNG as uint8 [H, W]; missing, truncated or corrupt files raise, and so
    does a header declaring an image too large to be a radar scan (before any allocation)."""
    if not path.is_file():
        raise DatasetError(path, "file not found")
    try:
        with Image.open(path) as im:
            if im.mode != "L":
                raise DatasetError(path, f"expected an 8-bit greyscale image, got mode {im.mode}")
            if im.width * im.height > MAX_PIXELS:
                raise DatasetError(path, f"declares {im.width} x {im.height} pixels: too large")
            im.load()
            return np.asarray(im)
    except (
        UnidentifiedImageError,
        OSError,
        SyntaxError,
        ValueError,
        Image.DecompressionBombError,
    ) as e:
        raise DatasetError(path, f"corrupt or truncated PNG ({e})") from e


def read_navtech_png(
    path: Path, azimuths: int, encoder_size: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A Navtech polar PNG with Oxford's metadata columns (Boreas keeps them) -> (int64 azimuth
    timestamps, uint16 encoder counts, uint8 power [azimuths, bins]); a wrong shape, an empty
    azimuth row or an encoder count past a full turn raises."""
    img = read_gray_png(path)
    meta_cols = NAVTECH_METADATA_COLUMNS
    if img.shape[0] != azimuths or img.shape[1] <= meta_cols:
        hint = " (rotated by 90 degrees?)" if img.shape[1] == azimuths else ""
        raise DatasetError(
            path,
            f"wrong shape {img.shape[0]} x {img.shape[1]}{hint}: expected {azimuths} azimuth "
            f"rows x {meta_cols} metadata + range-bin columns",
        )
    meta = np.ascontiguousarray(img[:, :meta_cols])
    stamps = meta[:, :8].copy().view("<i8").ravel()
    encoder = meta[:, 8:10].copy().view("<u2").ravel()
    power = img[:, meta_cols:]
    empty = np.nonzero(~power.any(axis=1))[0]
    if len(empty):
        raise DatasetError(
            path, f"{len(empty)} azimuth row(s) are all zero (first: row {int(empty[0])})"
        )
    if (encoder >= encoder_size).any():
        raise DatasetError(path, f"encoder counts above {encoder_size - 1}")
    return stamps, encoder, power


def read_points_bin(path: Path, channel_major: bool, fields: int = 4) -> np.ndarray:
    """float32 point file -> [N, 4] (x, y, z, intensity), sensor frame.

    `channel_major`: Oxford stores 4 x N (all x, then all y, ...); MulRan stores N x 4.
    `fields`: float32 values per point; Boreas stores 6 (x, y, z, intensity, ring, time), of
    which the first 4 are kept (and checked).
    """
    if not path.is_file():
        raise DatasetError(path, "file not found")
    size = path.stat().st_size
    if size % (4 * fields):
        raise DatasetError(
            path,
            f"size {size} bytes is not a whole number of points ({4 * fields} bytes = {fields} "
            "float32 each)",
        )
    data = np.fromfile(path, dtype="<f4")
    pts = data.reshape(fields, -1).T if channel_major else data.reshape(-1, fields)
    pts = pts[:, :4]
    # whole-array tests first: a per-point reduction over 4 interleaved values is 5x slower
    finite = np.isfinite(pts)
    if not finite.all():
        bad = ~finite.all(axis=1)
        first = int(np.argmax(bad))
        problem = f"{int(bad.sum())} point(s) with NaN or inf (first: point {first})"
        raise DatasetError(path, problem)
    xyz = np.abs(pts[:, :3])
    if xyz.max(initial=0.0) > MAX_POINT_M:  # no sensor sees that far; moved, it would overflow
        far = xyz.max(axis=1) > MAX_POINT_M
        first = int(np.argmax(far))
        problem = f"{int(far.sum())} point(s) farther than {MAX_POINT_M:g} m (first: point {first})"
        raise DatasetError(path, problem)
    return np.ascontiguousarray(pts, dtype=np.float32)


def read_navtech_scan(
    path: Path, encoder_size: int, range_resolution: float, timestamp: int
) -> RadarScan:
    """One Oxford-style Navtech PNG (Oxford, Boreas) as a RadarScan: power in [0, 1], bearings
    counter-clockwise from the radar's +x."""
    _, encoder, power = read_navtech_png(path, NAVTECH_AZIMUTHS, encoder_size)
    return RadarScan(
        power=power.astype(np.float32) / np.float32(255.0),
        bearings=navtech_bearings(encoder, encoder_size),
        range_resolution=range_resolution,
        timestamp=timestamp,
    )


def transform_cloud(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to [N, 4] (x, y, z, intensity) points; intensity passes through."""
    out = np.empty_like(points, dtype=np.float32)
    xyz = points[:, :3].astype(np.float64) @ matrix[:3, :3].T + matrix[:3, 3]
    out[:, :3] = xyz
    out[:, 3] = points[:, 3]
    return out


def planar_mount(matrix: np.ndarray) -> Mount:
    """The (x, y, z, yaw) of a sensor from its 4x4 sensor-to-vehicle transform (our frame)."""
    yaw = float(np.arctan2(matrix[1, 0], matrix[0, 0]))
    return Mount(x=float(matrix[0, 3]), y=float(matrix[1, 3]), z=float(matrix[2, 3]), yaw=yaw)


def read_csv_table(path: Path, required: tuple[str, ...]) -> tuple[list[str], np.ndarray]:
    """A comma-separated file with a header row -> (header, str array [rows, columns]).

    Raises on a missing file, missing required columns, ragged rows or no data rows.
    """
    if not path.is_file():
        raise DatasetError(path, "file not found")
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    lines = [ln for ln in lines if ln.strip()]
    if not lines:
        raise DatasetError(path, "empty file")
    header = [h.strip() for h in lines[0].split(",")]
    missing = [c for c in required if c not in header]
    if missing:
        raise DatasetError(path, f"missing column(s) {', '.join(missing)} in header {header}")
    rows = [ln.split(",") for ln in lines[1:]]
    if not rows:
        raise DatasetError(path, "no data rows after the header")
    widths = np.fromiter((len(r) for r in rows), dtype=np.int64, count=len(rows))
    ragged = np.nonzero(widths != len(header))[0]
    if len(ragged):
        k = int(ragged[0])
        problem = f"line {k + 2}: {widths[k]} values, expected {len(header)} (truncated file?)"
        raise DatasetError(path, problem)
    return header, np.asarray(rows, dtype=str)


def _parse_column(
    path: Path, column: np.ndarray, name: str, first_line: int, dtype: type, what: str
) -> np.ndarray:
    """A str column as `dtype`; the first value that does not parse names its line."""
    try:
        return np.char.strip(column).astype(dtype)
    except (ValueError, OverflowError):
        parse = int if dtype is np.int64 else float
        for k, v in enumerate(column):
            try:
                if not -(2**63) <= parse(v) < 2**63:
                    raise OverflowError
            except (ValueError, OverflowError):
                raise DatasetError(
                    path, f"line {k + first_line}: {name} {v.strip()!r} is not {what}"
                ) from None
        raise


def to_int64(path: Path, column: np.ndarray, name: str, first_line: int = 2) -> np.ndarray:
    """Parse a str column as int64 exactly (timestamps must not pass through float64)."""
    return _parse_column(path, column, name, first_line, np.int64, "an integer")


def to_float64(path: Path, column: np.ndarray, name: str, first_line: int = 2) -> np.ndarray:
    """Parse a str column as float64; non-numbers and non-finite values name their line."""
    out = _parse_column(path, column, name, first_line, np.float64, "a number")
    bad = np.nonzero(~np.isfinite(out))[0]
    if len(bad):
        raise DatasetError(path, f"line {int(bad[0]) + first_line}: {name} is not finite")
    return out


def check_increasing(path: Path, times: np.ndarray, what: str, first_line: int = 2) -> None:
    """Timestamps must strictly increase; say where they do not."""
    bad = np.nonzero(np.diff(times) <= 0)[0]
    if len(bad):
        k = int(bad[0]) + 1
        raise DatasetError(
            path,
            f"{what} out of order at line {k + first_line}: {times[k]} after {times[k - 1]}",
        )


def check_covered(path: Path, pose_times: np.ndarray, query: np.ndarray, what: str) -> None:
    """Every query time must lie inside the pose file's time span (no silent extrapolation)."""
    outside = (query < pose_times[0]) | (query > pose_times[-1])
    if outside.any():
        first = int(query[np.argmax(outside)])
        raise DatasetError(
            path,
            f"timestamps missing: {int(outside.sum())} {what} (first {first}) lie outside the "
            f"pose span {int(pose_times[0])}..{int(pose_times[-1])}",
        )


def within_pose_span(stamps_us: np.ndarray, pose_times_us: np.ndarray) -> np.ndarray:
    """bool mask of the sensor stamps a pose file covers (scans outside it cannot be placed)."""
    return (stamps_us >= pose_times_us[0]) & (stamps_us <= pose_times_us[-1])
