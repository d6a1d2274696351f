"""Localisation figures: trajectories over the map with one scan drawn at its estimated pose,
the precision-recall of accepting poses by score, and recall against the sequence length."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from radar2lidar.geometry import transform_points
from radar2lidar.plotting.common import BAD, GOOD, GREY, new_figure, save_figure

MAX_MAP_POINTS = 200_000


def map_points(occ, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """World points of the occupied cells inside the box [lo, hi] (thinned for drawing)."""
    corners = np.array([[x, y] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
    px = occ.world_to_pixel(corners)
    h, w = occ.shape
    c0, r0 = np.clip(px.min(axis=0), 0, [w, h])
    c1, r1 = np.clip(px.max(axis=0) + 1, 0, [w, h])
    rows, cols = np.nonzero(occ.occupied[r0:r1, c0:c1])
    step = max(1, len(rows) // MAX_MAP_POINTS)
    return occ.pixel_to_world(np.column_stack([cols[::step] + c0, rows[::step] + r0]))


def plot_localization(path: Path, db, poses, accepted, truth, scan: int, detections) -> Path:
    """Left: the database route, the estimated poses (accepted green, rejected red) and the
    truth over the map. Right: scan `scan`'s radar detections drawn at its estimated pose."""
    fig = new_figure(12, 6)
    left, right = fig.subplots(1, 2)
    shown = [poses[:, :2], db.prepared.poses[:, :2]] + ([] if truth is None else [truth[:, :2]])
    lo, hi = np.min([s.min(0) for s in shown], 0) - 60, np.max([s.max(0) for s in shown], 0) + 60
    here = poses[scan]
    if db.occupancy is not None:
        pts = map_points(db.occupancy, lo, hi)
        left.scatter(pts[:, 1], pts[:, 0], s=0.2, c="#444444", linewidths=0)
        near = pts[np.abs(pts - here[:2]).max(axis=1) < 90]
        right.scatter(near[:, 1], near[:, 0], s=0.5, c="#444444", linewidths=0, label="lidar map")
    left.plot(db.prepared.poses[:, 1], db.prepared.poses[:, 0], c=GREY, lw=1, label="database")
    if truth is not None:
        left.plot(truth[:, 1], truth[:, 0], c="black", lw=1.2, label="truth")
    for ok, colour, label in ((True, GOOD, "accepted"), (False, BAD, "rejected")):
        sel = accepted == ok
        left.scatter(poses[sel, 1], poses[sel, 0], s=8, c=colour, label=label, zorder=3)
    world = transform_points(here, detections)
    right.scatter(world[:, 1], world[:, 0], s=2, c="#e76f51", label="radar detections")
    right.scatter([here[1]], [here[0]], marker="^", s=60, c=GOOD, label="estimate", zorder=4)
    if truth is not None:
        right.scatter(
            [truth[scan, 1]], [truth[scan, 0]], marker="x", s=60, c="black", label="truth"
        )
    right.set_xlim(here[1] - 85, here[1] + 85)
    right.set_ylim(here[0] - 85, here[0] + 85)
    for ax, title in ((left, "estimated trajectory"), (right, f"scan {scan} at its estimate")):
        ax.set_aspect("equal")
        ax.invert_xaxis()  # y points left: x up, y left, as seen from above
        ax.set_xlabel("y (m)")
        ax.set_ylabel("x (m)")
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=7, loc="upper right")
    return save_figure(fig, path)


def plot_accepted_pr(path: Path, pr: dict, correct_m: float) -> Path:
    fig = new_figure(5, 4)
    ax = fig.subplots()
    ax.plot(pr["recall"], pr["precision"], c=GOOD, drawstyle="steps-post")
    ax.set_xlabel("recall (correct accepted poses / all scans)")
    ax.set_ylabel("precision")
    ax.set_xlim(0, 1.02)
    ax.set_ylim(0, 1.02)
    ax.set_title(f"accepting poses by score (correct: within {correct_m:g} m)", fontsize=9)
    return save_figure(fig, path)


def plot_recall(path: Path, by_n: dict[str, dict[str, float]]) -> Path:
    fig = new_figure(5, 4)
    ax = fig.subplots()
    n = np.array([int(k) for k in by_n])
    for d in next(iter(by_n.values())):
        ax.plot(n, [100 * by_n[str(k)][d] for k in n], marker="o", label=f"within {d} m")
    ax.set_xlabel("scans fused (--sequence)")
    ax.set_ylabel("recall@1 (%)")
    ax.set_ylim(0, 102)
    ax.legend(fontsize=8)
    ax.set_title("place recall against sequence length", fontsize=9)
    return save_figure(fig, path)
