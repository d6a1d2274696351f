"""Simulated against real radar: one scan of each (polar, bird's eye) and their histograms."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from radar2lidar.plotting.common import new_figure, save_figure
from radar2lidar.preprocessing.cartesian import clockwise_scan, radar_to_cartesian
from radar2lidar.simulation.realism import intensity_stats


def compare_figure(
    sim: np.ndarray,
    sim_res: float,
    real: np.ndarray,
    real_res: float,
    out: Path,
    max_range: float = 80.0,
) -> dict:
    """Write a PNG with one simulated and one real scan (polar, Cartesian) and histograms;
    returns both scans' intensity statistics."""
    s_stats = intensity_stats(sim, sim_res, max_range)
    r_stats = intensity_stats(real, real_res, max_range)
    fig = Figure(figsize=(15, 9.5), dpi=80)
    ax = fig.subplots(2, 3)
    for row, (name, scans, res, st) in enumerate(
        [("simulated", sim, sim_res, s_stats), ("real Oxford", real, real_res, r_stats)]
    ):
        scan = scans[len(scans) // 2]
        bins = int(max_range / res)
        ax[row, 0].imshow(
            scan[:, :bins].T,
            aspect="auto",
            cmap="inferno",
            origin="lower",
            extent=[0, scan.shape[0], 0, bins * res],
            vmin=0,
            vmax=160,
        )
        ax[row, 0].set(title=f"{name}: polar", xlabel="azimuth (clockwise)", ylabel="range (m)")
        ax[row, 1].imshow(
            radar_to_cartesian(
                clockwise_scan(scan, res), max_range=max_range, cell=max_range / 200
            ),
            cmap="inferno",
            vmin=0,
            vmax=160,
            extent=[max_range, -max_range, -max_range, max_range],
        )
        ax[row, 1].set(
            title=f"{name}: bird's eye (forward up)", xlabel="y (m, left +)", ylabel="x (m)"
        )
        p = scans[..., :bins].ravel() / 255.0
        ax[row, 2].hist(
            p, bins=np.linspace(0, 0.6, 61), density=True, color="C0" if row == 0 else "C1"
        )
        ax[row, 2].set_yscale("log")
        txt = "\n".join(f"{k}: {v:.3f}" for k, v in st.items())
        ax[row, 2].text(
            0.55, 0.95, txt, transform=ax[row, 2].transAxes, va="top", family="monospace"
        )
        ax[row, 2].set(
            title=f"{name}: intensity/255 within {max_range:.0f} m", xlabel="intensity/255"
        )
    fig.tight_layout()
    save_figure(fig, out)
    return {"simulated": s_stats, "real": r_stats}


def cross_modal_figure(
    out: Path,
    real_radar: np.ndarray,
    sim_radar: np.ndarray,
    lidar: np.ndarray,
    real: dict,
    sim: dict,
    sim_title: str = "simulated radar",
) -> Path:
    """Real radar, simulated radar and lidar scan contexts at one place (the scan of median
    true-place distance), beside every scan's true-place distance and margin, real against
    simulated: the cross-modal gap at a glance."""
    k = int(np.argsort(real["per_scan"]["true_distance"])[len(real["true_index"]) // 2])
    fig = new_figure(17, 3.6)
    axes = fig.subplots(1, 4, width_ratios=[1, 1, 1, 0.8])
    panels = [
        (f"real radar (distance {real['per_scan']['true_distance'][k]:.2f})", real_radar[k]),
        (f"{sim_title} ({sim['per_scan']['true_distance'][k]:.2f})", sim_radar[k]),
        ("lidar at the true place", lidar[real["true_index"][k]]),
    ]
    for ax, (title, img) in zip(axes[:3], panels, strict=True):
        ax.imshow(img, aspect="auto", cmap="inferno", origin="lower", vmin=0, vmax=1)
        ax.set(title=title, xlabel="sector", ylabel="ring")
    ax = axes[3]
    for i, (name, stats) in enumerate([("real", real), ("simulated", sim)]):
        for j, key in enumerate(("true_distance", "margin")):
            values = np.asarray(stats["per_scan"][key])
            x = j * 3 + i + np.linspace(-0.15, 0.15, len(values))
            label = name if j == 0 else None
            ax.scatter(x, values, s=14, color=f"C{i}", label=label)
            ax.hlines(values.mean(), x.min() - 0.1, x.max() + 0.1, color=f"C{i}")
    ax.axhline(0, color="0.6", lw=0.8)
    ax.set_xticks(
        [0.5, 3.5], ["distance to the\ntrue-place lidar", "margin to the best\nwrong place"]
    )
    ax.set(title="per scan (line: mean)", ylabel="Scan Context distance")
    ax.legend(loc="upper right")
    return save_figure(fig, out)
