"""radar2lidar show: draw a radar frame with its lidar, or a prepared frame's scan contexts."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from radar2lidar.cli.common import console, friendly_errors
from radar2lidar.datasets.base import Mount, RadarScan
from radar2lidar.errors import DatasetError
from radar2lidar.io_utils import atomic_path


def radar_to_cartesian(
    scan: RadarScan, mount: Mount, max_range: float = 80.0, cell: float = 0.2
) -> np.ndarray:
    """Resample a polar scan onto a vehicle-frame grid: row 0 is x=+max_range (forward, top),
    column 0 is y=+max_range (left). Nearest azimuth, nearest bin; 0 outside the scan."""
    n = int(round(2 * max_range / cell))
    centres = max_range - (np.arange(n) + 0.5) * cell  # +max .. -max
    x, y = np.meshgrid(centres, centres, indexing="ij")  # rows: x, columns: y
    # vehicle -> radar frame
    dx, dy = x - mount.x, y - mount.y
    c, s = np.cos(mount.yaw), np.sin(mount.yaw)
    rx, ry = c * dx + s * dy, -s * dx + c * dy
    rng = np.hypot(rx, ry)
    bearing = np.mod(np.arctan2(ry, rx), 2 * np.pi)
    b = np.mod(scan.bearings, 2 * np.pi)
    order = np.argsort(b)
    bs = b[order]
    hi = np.searchsorted(bs, bearing) % len(bs)
    lo = (hi - 1) % len(bs)
    d_hi = np.abs(np.mod(bs[hi] - bearing + np.pi, 2 * np.pi) - np.pi)
    d_lo = np.abs(np.mod(bs[lo] - bearing + np.pi, 2 * np.pi) - np.pi)
    az = order[np.where(d_hi < d_lo, hi, lo)]
    bins = np.floor(rng / scan.range_resolution).astype(np.int64)
    inside = (bins < scan.power.shape[1]) & (rng <= max_range)
    out = np.zeros((n, n), dtype=np.float32)
    out[inside] = scan.power[az[inside], bins[inside]]
    return out


def draw_frame(
    radar_img: np.ndarray,
    lidar_xy: np.ndarray | None,
    max_range: float,
    title: str,
    out: Path,
) -> None:
    """Radar in grey, lidar points in colour; x forward up the picture, y left."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 8), dpi=120)
    # noise floor black, the brightest 0.5 % saturated; fall back to the full range when flat
    seen = radar_img[radar_img > 0]
    vmin, vmax = (float(np.median(seen)), float(np.percentile(seen, 99.5))) if len(seen) else (0, 1)
    if vmax <= vmin:
        vmin, vmax = 0.0, max(float(radar_img.max()), 1e-3)
    extent = (max_range, -max_range, -max_range, max_range)  # left=+y, right=-y, bottom, top
    ax.imshow(radar_img, cmap="gray", vmin=vmin, vmax=vmax, extent=extent, interpolation="nearest")
    if lidar_xy is not None and len(lidar_xy):
        ax.scatter(lidar_xy[:, 1], lidar_xy[:, 0], s=2.0, c="#ff3030", alpha=0.7, linewidths=0)
    ax.plot([0], [0], marker="^", color="#30a0ff", markersize=8)
    ax.set_xlim(max_range, -max_range)
    ax.set_ylim(-max_range, max_range)
    ax.set_xlabel("y (m), left is left")
    ax.set_ylabel("x (m), forward is up")
    ax.set_title(title, fontsize=9)
    ax.set_aspect("equal")
    fig.tight_layout()
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def _show_prepared(path: Path, frame: int, out: Path) -> None:
    try:
        from radar2lidar.preprocessing.figures import draw_prepared_frame
    except ImportError as e:
        raise DatasetError(
            path, f"drawing prepared files needs radar2lidar.preprocessing.figures ({e})"
        ) from e
    draw_prepared_frame(path, frame, out)


def register(app: typer.Typer) -> None:
    @app.command("show")
    @friendly_errors
    def show(
        dataset_dir: Annotated[
            Path, typer.Argument(help="A dataset folder, or a prepared .npz from `prepare`.")
        ],
        out: Annotated[Path, typer.Option("--out", help="PNG file to write.")],
        frame: Annotated[int, typer.Option("--frame", help="Radar frame index.")] = 0,
        max_range: Annotated[float, typer.Option(help="Half-width of the picture, m.")] = 80.0,
        z_min: Annotated[
            float, typer.Option(help="Lowest lidar point drawn, m relative to the radar plane.")
        ] = -1.5,
        z_max: Annotated[
            float, typer.Option(help="Highest lidar point drawn, m relative to the radar plane.")
        ] = 3.0,
    ) -> None:
        """Draw radar frame I in Cartesian (vehicle frame, x forward up, y left) with that
        frame's lidar points over it in red. If the conventions are right, walls line up.

        Example:

            radar2lidar show ../shared/real/oxford-radar-partial --frame 3 --out frame3.png
        """
        if dataset_dir.is_file() and dataset_dir.suffix == ".npz":
            _show_prepared(dataset_dir, frame, out)
            console.print(f"wrote {out}")
            return
        from radar2lidar.datasets.factory import open_sequence

        seq = open_sequence(dataset_dir)  # works without a pose file too
        if not 0 <= frame < len(seq):
            raise DatasetError(dataset_dir, f"frame {frame} out of range (0..{len(seq) - 1})")
        scan = seq.radar(frame)
        img = radar_to_cartesian(scan, seq.radar_mount, max_range)
        lidar_xy = None
        note = "radar only (no lidar)"
        if seq.has_lidar:
            k = seq.nearest_lidar(frame)
            pts = seq.lidar_scan(k)
            dz = pts[:, 2] - seq.radar_mount.z  # drop the road surface: it hides the walls
            keep = (np.abs(pts[:, :2]).max(axis=1) <= max_range) & (dz >= z_min) & (dz <= z_max)
            lidar_xy = pts[keep, :2]
            dt = (int(seq.lidar_timestamps[k]) - int(seq.timestamps[frame])) / 1e3
            note = f"lidar scan {k} ({dt:+.0f} ms, {len(lidar_xy)} pts)"
        title = f"{seq.layout} {seq.name}  frame {frame}  t={scan.timestamp} us\n{note}"
        draw_frame(img, lidar_xy, max_range, title, out)
        console.print(f"wrote {out}: frame {frame}, {note}")
