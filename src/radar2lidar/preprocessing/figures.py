"""Pictures of prepared frames: radar and lidar scan contexts side by side, plus the submap.

The submap is not stored (it is large and only needed for inspection), so it is recomputed from
the source dataset recorded in the prepared file, when that dataset is still there and unchanged.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from radar2lidar.errors import DatasetError, Radar2LidarError
from radar2lidar.io_utils import atomic_path
from radar2lidar.preprocessing.store import PreparedSequence, load_prepared


def recompute_submap(prepared: PreparedSequence, row: int) -> tuple[np.ndarray | None, str]:
    """The row's lidar submap (radar frame) from the source dataset, or None and the reason."""
    from radar2lidar.preprocessing.prepare import open_dataset_default, sequence_fingerprint
    from radar2lidar.preprocessing.submaps import SubmapAccumulator, plan_submaps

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


def prepared_frame_figure(
    prepared: PreparedSequence, row: int, submap: np.ndarray | None, note: str
):
    """A matplotlib Figure: radar SC | lidar SC | Cartesian submap (when given)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = prepared.config
    panels = 3 if submap is not None else 2
    fig, axes = plt.subplots(1, panels, figsize=(5 * panels, 4.6), dpi=110)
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
        ax.add_patch(plt.Circle((0, 0), r, fill=False, color="grey", lw=0.8))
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
    import matplotlib.pyplot as plt

    prepared = load_prepared(prepared_path)
    if not 0 <= frame < len(prepared):
        raise DatasetError(prepared_path, f"frame {frame} out of range (0..{len(prepared) - 1})")
    submap, note = recompute_submap(prepared, frame)
    fig = prepared_frame_figure(prepared, frame, submap, note)
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return Path(out_png)
