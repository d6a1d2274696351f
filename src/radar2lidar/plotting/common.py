"""One way to make and save a figure: matplotlib's object API, written atomically.

`Figure()` needs no pyplot and no backend, so importing or drawing never changes the backend of
the program that uses radar2lidar (a notebook, say), and no figure is left open.
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.figure import Figure

from radar2lidar.io_utils import atomic_path

GOOD, BAD, GREY = "#2a9d3f", "#d62728", "#9a9a9a"


def new_figure(width: float, height: float, dpi: int = 110) -> Figure:
    return Figure(figsize=(width, height), dpi=dpi, layout="constrained")


def save_figure(fig: Figure, path: Path, dpi: int | None = None) -> Path:
    """Write `fig` as a PNG at `path` (temporary file, then rename); returns the path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi or fig.dpi)
    return path
