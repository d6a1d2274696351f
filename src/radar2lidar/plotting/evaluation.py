"""PNG figures of an evaluation (paper Figs. 3-6): PR curves, similarity matrices, matches on
the trajectory, detected loops, a radar-query case study and sweep plots."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.collections import LineCollection

from radar2lidar.plotting.common import BAD, GOOD, GREY, new_figure, save_figure


def plot_pr_curves(path: Path, task: str, curves: Mapping[str, Mapping]) -> Path:
    """One task's PR curves, one line per method; `curves` maps a name to a PR summary."""
    fig = new_figure(4.5, 4)
    ax = fig.subplots()
    for name, pr in curves.items():
        if pr.get("recall"):
            ax.plot(pr["recall"], pr["precision"], label=f"{name} (F1 {pr['max_f1']:.2f})")
    ax.set(
        xlabel="recall",
        ylabel="precision",
        title=f"{task} precision-recall",
        xlim=(0, 1),
        ylim=(0, 1.02),
    )
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left", fontsize=8)
    return save_figure(fig, path)


def _thin(m: np.ndarray, side: int = 800) -> np.ndarray:
    step = max(1, int(np.ceil(max(m.shape) / side)))
    return m[::step, ::step]


def plot_similarity(path: Path, gt: np.ndarray, similarity: np.ndarray, title: str) -> Path:
    """Ground-truth and predicted query-database similarity side by side."""
    fig = new_figure(9, 4.2)
    axes = fig.subplots(1, 2)
    axes[0].imshow(_thin(gt.astype(np.float32)), cmap="gray_r", aspect="auto")
    axes[0].set_title("ground truth (within d)")
    im = axes[1].imshow(_thin(similarity), cmap="viridis", aspect="auto")
    axes[1].set_title(f"{title} similarity")
    fig.colorbar(im, ax=axes[1], fraction=0.046, label="similarity = -distance")
    for ax in axes:
        ax.set(xlabel="database frame", ylabel="query frame")
    return save_figure(fig, path)


def plot_matches(
    path: Path,
    query_poses: np.ndarray,
    db_poses: np.ndarray,
    top1: np.ndarray,
    correct: np.ndarray,
    title: str,
) -> Path:
    """Database trajectory with each query coloured by its top-1 outcome; wrong ones linked."""
    fig = new_figure(6, 6)
    ax = fig.subplots()
    ax.plot(db_poses[:, 0], db_poses[:, 1], color=GREY, lw=1, label="database")
    wrong = ~correct
    seg = np.stack([query_poses[wrong, :2], db_poses[top1[wrong], :2]], axis=1)
    ax.add_collection(LineCollection(seg, colors=BAD, lw=0.5, alpha=0.4))
    ax.scatter(*query_poses[correct, :2].T, s=5, c=GOOD, label=f"correct ({correct.sum()})")
    ax.scatter(*query_poses[wrong, :2].T, s=5, c=BAD, label=f"wrong ({wrong.sum()})")
    ax.set(title=title, xlabel="x (m)", ylabel="y (m)", aspect="equal")
    ax.legend(loc="best", fontsize=8)
    return save_figure(fig, path)


def plot_loops(
    path: Path,
    poses: np.ndarray,
    top1: np.ndarray,
    detected: np.ndarray,
    correct: np.ndarray,
    title: str,
) -> Path:
    """One session's trajectory with every detected loop drawn to its matched earlier frame."""
    fig = new_figure(6, 6)
    ax = fig.subplots()
    ax.plot(poses[:, 0], poses[:, 1], color=GREY, lw=1)
    for ok, colour, label in ((True, GOOD, "true loop"), (False, BAD, "false loop")):
        sel = detected & (correct == ok) & (top1 >= 0)
        seg = np.stack([poses[sel, :2], poses[top1[sel], :2]], axis=1)
        ax.add_collection(LineCollection(seg, colors=colour, lw=0.8, alpha=0.7))
        ax.scatter(*poses[sel, :2].T, s=6, c=colour, label=f"{label} ({sel.sum()})")
    ax.set(title=title, xlabel="x (m)", ylabel="y (m)", aspect="equal")
    ax.legend(loc="best", fontsize=8)
    return save_figure(fig, path)


def _square(sig: np.ndarray) -> np.ndarray:
    """A signature as a square image on a log scale (its DC term would hide everything else)."""
    mag = np.abs(np.asarray(sig, np.float64))
    mag = np.log1p(mag / (np.median(mag) + 1e-12))
    side = int(round(np.sqrt(mag.size)))
    return mag.reshape(side, side) if side * side == mag.size else mag.reshape(1, -1)


def plot_case_study(path: Path, rows: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray]]):
    """Rows of (label, scan context, embedding, signature): a query, its match, a wrong one."""
    fig = new_figure(11, 2.3 * len(rows))
    axes = fig.subplots(len(rows), 3, squeeze=False)
    names = ("scan context", "embedding", "signature (log magnitude)")
    for r, (label, sc, emb, sig) in enumerate(rows):
        for c, img in enumerate((sc, emb, _square(sig))):
            ax = axes[r, c]
            ax.imshow(img, cmap="magma" if c < 2 else "viridis", aspect="auto")
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(names[c])
        axes[r, 0].set_ylabel(label, fontsize=8)
    return save_figure(fig, path)


_METHOD_COLOURS = {"Scan Context": "#7f7f7f", "DiSCO": "#1f77b4", "Joint": "#d62728"}
_TASK_LINES = {"R2L": "-", "L2L": "--", "R2R": ":", "L2R": "-."}


def _style(name: str) -> dict:
    """One colour per method and one line style per task, for series named 'Method TASK'."""
    method, _, task = name.rpartition(" ")
    style = {}
    if method in _METHOD_COLOURS:
        style["color"] = _METHOD_COLOURS[method]
    if task in _TASK_LINES:
        style["linestyle"] = _TASK_LINES[task]
    return style


def plot_sweep(
    path: Path, x: Sequence, series: Mapping[str, Sequence[float]], xlabel: str, title: str
) -> Path:
    """Recall@1 (%) against a swept parameter, one line (or bar group) per series."""
    fig = new_figure(5, 4)
    ax = fig.subplots()
    numeric = all(isinstance(v, (int, float)) for v in x)
    if numeric:
        for name, ys in series.items():
            ax.plot(list(x), [100 * y for y in ys], marker="o", label=name, **_style(name))
    else:
        width = 0.8 / max(1, len(series))
        for i, (name, ys) in enumerate(series.items()):
            pos = np.arange(len(x)) + i * width
            ax.bar(pos, [100 * y for y in ys], width=width, label=name)
        ax.set_xticks(np.arange(len(x)) + 0.4 - width / 2, list(x))
    ax.set(xlabel=xlabel, ylabel="recall@1 (%)", title=title, ylim=(0, 100))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)
