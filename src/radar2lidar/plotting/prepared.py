"""Pictures of prepared frames: radar and lidar scan contexts side by side, plus the submap.

The submap is not stored (it is large and only needed for inspection); preprocessing.source
rebuilds it from the source dataset when that is still there and unchanged.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from radar2lidar.errors import DatasetError
from radar2lidar.plotting.common import save_figure
from radar2lidar.preprocessing.source import recompute_submap
from radar2lidar.preprocessing.store import PreparedSequence, load_prepared


def prepared_frame_figure(
    prepared: PreparedSequence, row: int, submap: np.ndarray | None, note: str
) -> Figure:
    """Radar SC | lidar SC | Cartesian submap (when given)."""
    cfg = prepared.config
    panels = 3 if submap is not None else 2
    fig = Figure(figsize=(5 * panels, 4.6), dpi=110)
    axes = fig.subplots(1, panels)
    extent = (0, 360, cfg.max_range, 0)  # x: clockwise degrees from forward, y: range
    for ax, img, label in (
        (axes[0], prepared.radar_sc[row] / 255.0, "radar scan context"),
        (axes[1], prepared.lidar_sc[row].astype(np.float32), "lidar scan context"),
    ):
        ax.imshow(img, cmap="magma", vmin=0, vmax=1, extent=extent, aspect="auto")
        ax.set_title(f"{label} ({cfg.rings} x {cfg.sectors})", fontsize=9)
        ax.set_xlabel("sector: degrees clockwise from forward")
        ax.set_ylabel("ring: range (m)")
    if submap is not None:
        ax = axes[2]
        r = cfg.max_range
        inside = np.hypot(submap[:, 0], submap[:, 1]) <= r
        ax.scatter(submap[inside, 1], submap[inside, 0], s=0.4, c=submap[inside, 2], cmap="viridis")
        ax.add_patch(Circle((0, 0), r, fill=False, color="grey", lw=0.8))
        ax.plot([0], [0], marker="^", color="red", markersize=7)
        ax.set_xlim(r, -r)
        ax.set_ylim(-r, r)
        ax.set_aspect("equal")
        ax.set_title(f"lidar submap, radar frame ({inside.sum()} voxels)", fontsize=9)
        ax.set_xlabel("y (m), left is left")
        ax.set_ylabel("x (m), forward is up")
    i = int(prepared.frame_index[row])  # type: ignore[index]
    title = f"{prepared.name}  row {row} (radar frame {i}, t={int(prepared.timestamps[row])} us)"
    if submap is None:
        title += f"\nscan contexts only: {note}"
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def draw_prepared_frame(prepared_path: Path, frame: int, out_png: Path) -> Path:
    """Draw row `frame` of a prepared .npz to `out_png` (atomically); returns `out_png`."""
    prepared = load_prepared(prepared_path)
    if not 0 <= frame < len(prepared):
        raise DatasetError(prepared_path, f"frame {frame} out of range (0..{len(prepared) - 1})")
    submap, note = recompute_submap(prepared, frame)
    return save_figure(prepared_frame_figure(prepared, frame, submap, note), out_png)
