"""Simulated against real radar: one scan of each (polar, bird's eye) and their histograms."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from radar2lidar.plotting.common import save_figure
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
