"""Real radar queries beside their top-1 lidar match and the lidar at their true place."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from radar2lidar.plotting.common import BAD, GOOD, new_figure, save_figure
from radar2lidar.preprocessing.store import PreparedSequence

MAX_ROWS = 12


def plot_real_matches(
    path: Path,
    title: str,
    queries: PreparedSequence,
    database: PreparedSequence,
    top1: np.ndarray,
    good_within_m: float = 10.0,
) -> Path:
    """One row per query (at most MAX_ROWS, evenly spread): its radar scan context, the top-1
    lidar scan context (green within `good_within_m` of the truth, else red) and the lidar
    scan context of the database frame nearest the truth."""
    rows = np.unique(np.linspace(0, len(queries) - 1, min(len(queries), MAX_ROWS)).astype(int))
    fig = new_figure(10, 1.5 * len(rows) + 0.6)
    axes = fig.subplots(len(rows), 3, squeeze=False)
    for r, i in enumerate(rows):
        gap = np.linalg.norm(database.poses[:, :2] - queries.poses[i, :2], axis=1)
        j, true = int(top1[i]), int(np.argmin(gap))
        panels = (
            (queries.radar_sc[i], f"real radar {i}", "black"),
            (
                database.lidar_sc[j],
                f"top-1: frame {j}, {gap[j]:.0f} m off",
                GOOD if gap[j] <= good_within_m else BAD,
            ),
            (database.lidar_sc[true], f"true place: frame {true} ({gap[true]:.1f} m)", "black"),
        )
        for c, (img, label, colour) in enumerate(panels):
            ax = axes[r, c]
            ax.imshow(img, cmap="magma", aspect="auto", interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(label, fontsize=7, color=colour)
    fig.suptitle(f"{title}: real radar queries, R2L", fontsize=9)
    return save_figure(fig, path)


def plot_recall_against_places(path: Path, scale: dict) -> Path:
    """Recall@1 against the number of wrong places, one line per method: real radar (10 m)
    beside simulated radar (the evaluation's threshold), from `benchmark real`'s scale study."""
    panels = [(q, d) for q, d in (("real", "10"), ("simulated", "3")) if q in scale]
    fig = new_figure(5.0 * len(panels), 3.6)
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    for ax, (queries, d) in zip(axes, panels, strict=True):
        counts = sorted(scale[queries], key=int)
        for method in scale[queries][counts[0]]:
            recall = [100 * scale[queries][n][method]["recall@1_by_distance"][d] for n in counts]
            ax.plot([int(n) for n in counts], recall, marker="o", label=method)
        ax.set_xscale("symlog", linthresh=100)
        ax.set_xlabel("wrong places in the database")
        ax.set_ylabel(f"R2L recall@1 within {d} m (%)")
        ax.set_ylim(-2, 102)
        ax.set_title(f"{queries} radar queries", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    return save_figure(fig, path)
