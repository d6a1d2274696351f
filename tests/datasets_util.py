"""Writers for tiny Oxford and MulRan folders in the datasets' exact on-disk formats.

These write what the real datasets ship (not what our readers produce), so the reader tests check
the conversion against an independent statement of each format.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

OXFORD_BINS = 3768
MULRAN_BINS = 3360
AZ = 400


def oxford_radar_png(
    path: Path,
    power: np.ndarray,
    azimuth_ts: np.ndarray,
    encoder: np.ndarray | None = None,
    valid: int = 255,
) -> None:
    """400 rows: int64 ts (cols 0-7), uint16 encoder (8-9), valid flag (10), uint8 bins."""
    n = power.shape[0]
    if encoder is None:
        encoder = np.round(np.arange(n) * 5600 / n).astype(np.uint16)
    img = np.zeros((n, 11 + power.shape[1]), dtype=np.uint8)
    img[:, :8] = np.asarray(azimuth_ts, "<i8").reshape(-1, 1).view(np.uint8)
    img[:, 8:10] = np.asarray(encoder, "<u2").reshape(-1, 1).view(np.uint8)
    img[:, 10] = valid
    img[:, 11:] = power
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img, mode="L").save(path)


def oxford_power(seed: int, bins: int = OXFORD_BINS) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.integers(1, 60, size=(AZ, bins), dtype=np.uint8)


def velodyne_bin(path: Path, points: np.ndarray) -> None:
    """Oxford Velodyne .bin: float32, 4 x N channel-major (x..., y..., z..., intensity...)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    np.ascontiguousarray(np.asarray(points, np.float32).T).tofile(path)


def ouster_bin(path: Path, points: np.ndarray) -> None:
    """MulRan Ouster .bin: float32, N x 4 interleaved."""
    path.parent.mkdir(parents=True, exist_ok=True)
    np.ascontiguousarray(np.asarray(points, np.float32)).tofile(path)


def write_oxford(
    root: Path,
    n: int = 3,
    t0: int = 1_547_131_046_353_776,
    period: int = 250_000,
    bins: int = 64,
    odometry: list[tuple[float, float, float]] | None = None,
    lidar: bool = False,
) -> np.ndarray:
    """A small Oxford folder: n radar scans, radar.timestamps, gt/radar_odometry.csv with the
    given per-step (x, y, yaw) in Oxford's frame (default 1 m forward), optional Velodynes.
    Returns the radar timestamps."""
    stamps = t0 + period * np.arange(n, dtype=np.int64)
    for k, t in enumerate(stamps):
        az_ts = t + np.arange(AZ, dtype=np.int64) * (period // AZ)
        oxford_radar_png(root / "radar" / f"{t}.png", oxford_power(k, bins), az_ts)
    (root / "radar.timestamps").write_text("".join(f"{t} 1\n" for t in stamps))
    steps = odometry if odometry is not None else [(1.0, 0.0, 0.0)] * (n - 1)
    rows = [
        "source_timestamp,destination_timestamp,x,y,z,roll,pitch,yaw,"
        "source_radar_timestamp,destination_radar_timestamp"
    ]
    for k, (x, y, yaw) in enumerate(steps):
        src, dst = stamps[k + 1], stamps[k]
        rows.append(f"{src + 125000},{dst + 125000},{x},{y},0,0,0,{yaw},{src},{dst}")
    (root / "gt").mkdir(parents=True, exist_ok=True)
    (root / "gt" / "radar_odometry.csv").write_text("\n".join(rows) + "\n")
    if lidar:
        for side in ("left", "right"):
            lt = stamps + (3_000 if side == "left" else 5_000)
            for t in lt:
                velodyne_bin(root / f"velodyne_{side}" / f"{t}.bin", np.zeros((0, 4)))
            (root / f"velodyne_{side}.timestamps").write_text("".join(f"{t} 1\n" for t in lt))
    return stamps


def write_ins(root: Path, times: np.ndarray, north: np.ndarray, east: np.ndarray, yaw) -> None:
    """gps/ins.csv with the SDK's column order (northing/easting at 5-6, roll/pitch/yaw last)."""
    head = (
        "timestamp,ins_status,latitude,longitude,altitude,northing,easting,down,utm_zone,"
        "velocity_north,velocity_east,velocity_down,roll,pitch,yaw"
    )
    yaw = np.broadcast_to(np.asarray(yaw, np.float64), np.shape(times))
    lines = [head]
    for t, n, e, h in zip(times, north, east, yaw, strict=True):
        lines.append(
            f"{int(t)},INS_SOLUTION_GOOD,51.76,-1.26,110.0,{n:.6f},{e:.6f},-110.0,30U,"
            f"0,0,0,0,0,{h:.6f}"
        )
    (root / "gps").mkdir(parents=True, exist_ok=True)
    (root / "gps" / "ins.csv").write_text("\n".join(lines) + "\n")


def mulran_polar_png(path: Path, img: np.ndarray, compress_level: int = 6) -> None:
    """MulRan polar radar PNG: uint8 [range bins, azimuths], one column per azimuth."""
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.asarray(img, np.uint8), mode="L").save(path, compress_level=compress_level)


def mulran_global_pose(root: Path, stamps_ns: np.ndarray, x, y, yaw=0.0, z=0.0) -> None:
    """MulRan global_pose.csv: per row the ns stamp, then the base pose in UTM metres as the
    row-major 3 x 4 [R | t], R a yaw about +z. x, y, yaw and z broadcast to the stamps."""
    stamps = np.asarray(stamps_ns, np.int64)
    x, y, yaw, z = (
        np.broadcast_to(np.asarray(v, np.float64), stamps.shape) for v in (x, y, yaw, z)
    )
    c, s = np.cos(yaw), np.sin(yaw)
    zero, one = np.zeros(stamps.shape), np.ones(stamps.shape)
    m = np.column_stack([c, -s, zero, x, s, c, zero, y, zero, zero, one, z]) + 0.0  # no "-0.0"
    lines = [
        ",".join([str(int(t))] + [repr(float(v)) for v in row])
        for t, row in zip(stamps, m, strict=True)
    ]
    root.mkdir(parents=True, exist_ok=True)
    (root / "global_pose.csv").write_text("\n".join(lines) + "\n")


def write_mulran(
    root: Path,
    n: int = 2,
    t0_ns: int = 1_566_535_940_872_706_000,
    period_ns: int = 250_000_000,
    utm: tuple[float, float] = (353_123.456789, 4_026_789.123456),
    speed: float = 4.0,
    lidar: bool = True,
) -> np.ndarray:
    """A small MulRan folder driving east (UTM +x) at `speed` m/s. Returns radar ns stamps."""
    stamps = t0_ns + period_ns * np.arange(n, dtype=np.int64)
    rng = np.random.default_rng(0)
    for t in stamps:
        mulran_polar_png(
            root / "sensor_data" / "radar" / "polar" / f"{t}.png",
            rng.integers(1, 50, size=(MULRAN_BINS, AZ), dtype=np.uint8),
        )
        if lidar:
            pts = np.array([[0, 0, 0, 7], [10, 0, 0, 9]], np.float32)
            ouster_bin(root / "sensor_data" / "Ouster" / f"{t + 1_000_000}.bin", pts)
    # poses at 10 Hz covering the radar span with margin
    pt = np.arange(stamps[0] - 200_000_000, stamps[-1] + 300_000_000, 100_000_000)
    mulran_global_pose(root, pt, utm[0] + speed * (pt - stamps[0]) / 1e9, utm[1], z=19.0)
    return stamps


# --- Boreas ----------------------------------------------------------------------------------
BOREAS_HEAD = (
    "GPSTime,easting,northing,altitude,vel_east,vel_north,vel_up,roll,pitch,heading,"
    "angvel_z,angvel_y,angvel_x"
)
LIDAR_RIGHT_OF_RADAR = np.arctan2(0.7274135642622281, 0.6861993198242922)  # 46.7 degrees


def boreas_radar_png(path: Path, power: np.ndarray, stamp: int) -> None:
    """A Boreas polar PNG: Oxford's 11 metadata columns, named by azimuth 400 / 2 - 1."""
    n = len(power)
    az_ts = stamp + (np.arange(n, dtype=np.int64) - (n // 2 - 1)) * 625
    oxford_radar_png(path, power, az_ts)


def boreas_lidar_bin(path: Path, points: np.ndarray) -> None:
    """Boreas lidar .bin: float32 N x 6 (x, y, z, intensity, ring, time), interleaved."""
    path.parent.mkdir(parents=True, exist_ok=True)
    pts = np.asarray(points, np.float32)
    if pts.shape[1] == 4:
        pts = np.column_stack([pts, np.zeros((len(pts), 2), np.float32)])
    np.ascontiguousarray(pts).tofile(path)


def boreas_pose_rows(times, east, north, roll, heading, up: float = 150.0) -> str:
    """An applanix/<sensor>_poses.csv: the header, then one row per time (zero velocities)."""
    rows = [BOREAS_HEAD]
    for t, e, n, r, h in zip(times, east, north, roll, heading, strict=True):
        e, n, r, h = (repr(float(v)) for v in (e, n, r, h))
        rows.append(f"{int(t)},{e},{n},{up},0,0,0,{r},0.0,{h},0,0,0")
    return "\n".join(rows) + "\n"


def write_boreas(
    root: Path,
    n: int = 3,
    t0: int = 1_630_597_331_060_160,
    bins: int = 64,
    utm: tuple[float, float] = (623_422.85, 4_848_820.47),
    speed: float = 4.0,
    forward: float = 0.3,
    lidar: bool = True,
) -> np.ndarray:
    """A small Boreas folder driving straight at `speed` m/s, its forward axis `forward` rad
    counter-clockwise from east. As DATA_REFERENCE.md and the real files state it: the radar
    rows have roll pi (z down) and heading = the forward angle; the lidar (z up, 0.21 m below
    the radar, turned 46.7 degrees right) has roll 0 and heading = minus its x axis' angle.
    Lidar scans: two points, 10 m along the lidar's x and y axes. Returns the radar stamps."""
    stamps = t0 + 250_000 * np.arange(n, dtype=np.int64)
    for k, t in enumerate(stamps):
        boreas_radar_png(root / "radar" / f"{t}.png", oxford_power(k, bins), int(t))

    def track(times):
        s = speed * (np.asarray(times) - stamps[0]) / 1e6
        return utm[0] + s * np.cos(forward), utm[1] + s * np.sin(forward)

    pt = np.arange(stamps[0] - 100_000, stamps[-1] + 150_000, 50_000)
    (root / "applanix").mkdir(parents=True, exist_ok=True)
    e, nn = track(pt)
    text = boreas_pose_rows(pt, e, nn, np.full(len(pt), np.pi), np.full(len(pt), forward))
    (root / "applanix" / "radar_poses.csv").write_text(text)
    if lidar:
        lt = stamps + 13_000
        for t in lt:
            pts = np.array([[10, 0, 0, 7], [0, 10, 0, 9]], np.float32)
            boreas_lidar_bin(root / "lidar" / f"{t}.bin", pts)
        heading = np.full(len(pt), -(forward - LIDAR_RIGHT_OF_RADAR))
        text = boreas_pose_rows(pt, e, nn, np.zeros(len(pt)), heading, up=150.0 - 0.21)
        (root / "applanix" / "lidar_poses.csv").write_text(text)
    return stamps
