"""A radar frame in Cartesian with its lidar drawn over it: the conventions check by eye."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from radar2lidar.plotting.common import save_figure


def draw_frame(
    radar_img: np.ndarray,
    lidar_xy: np.ndarray | None,
    max_range: float,
    title: str,
    out: Path,
) -> None:
    """Radar in grey, lidar points in colour; x forward up the picture, y left."""
    fig = Figure(figsize=(8, 8), dpi=120)
    ax = fig.subplots()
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
    save_figure(fig, out)
