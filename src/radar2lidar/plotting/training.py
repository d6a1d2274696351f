"""The training loss curve of a run."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from radar2lidar.plotting.common import save_figure


def plot_loss(path: Path, history: list[dict[str, Any]]) -> None:
    """Per-step loss and its per-epoch mean."""
    fig = Figure(figsize=(6, 3.5), dpi=120)
    ax = fig.add_subplot()
    steps = np.array([h["step"] for h in history])
    loss = np.array([h["loss"] for h in history])
    ax.plot(steps, loss, lw=0.6, alpha=0.5, label="batch")
    epochs = np.array([h["epoch"] for h in history])
    for e in np.unique(epochs):
        m = epochs == e
        ax.plot(steps[m], np.full(m.sum(), loss[m].mean()), color="C1", lw=2)
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_title("training loss (orange: epoch mean)")
    fig.tight_layout()
    save_figure(fig, path)
