"""radar2lidar show: draw a radar frame with its lidar, or a prepared frame's scan contexts."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from radar2lidar.cli.common import console, friendly_errors, reflow
from radar2lidar.errors import DatasetError


@friendly_errors
def show_command(
    dataset_dir: Annotated[
        Path, typer.Argument(help="A dataset folder, or a prepared .npz from `prepare`.")
    ],
    out: Annotated[Path, typer.Option("--out", help="PNG file to write.")],
    frame: Annotated[int, typer.Option("--frame", help="Radar frame index.")] = 0,
    max_range: Annotated[float, typer.Option(help="Half-width of the picture, m.")] = 80.0,
    z_min: Annotated[
        float, typer.Option(help="Lowest lidar point drawn, m relative to the radar plane.")
    ] = -1.5,
    z_max: Annotated[
        float, typer.Option(help="Highest lidar point drawn, m relative to the radar plane.")
    ] = 3.0,
) -> None:
    """Draw radar frame I in Cartesian (vehicle frame, x forward up, y left) with that
    frame's lidar points over it in red. If the conventions are right, walls line up.

    [bold]Example[/]:

        radar2lidar show ../shared/real/oxford-radar-partial --frame 3 --out frame3.png
    """
    if dataset_dir.is_file() and dataset_dir.suffix == ".npz":
        from radar2lidar.plotting.prepared import draw_prepared_frame

        draw_prepared_frame(dataset_dir, frame, out)
        console.print(f"wrote {out}")
        return
    import numpy as np

    from radar2lidar.datasets.factory import open_sequence
    from radar2lidar.plotting.frames import draw_frame
    from radar2lidar.preprocessing.cartesian import radar_to_cartesian

    seq = open_sequence(dataset_dir)  # works without a pose file too
    if not 0 <= frame < len(seq):
        raise DatasetError(dataset_dir, f"frame {frame} out of range (0..{len(seq) - 1})")
    scan = seq.radar(frame)
    img = radar_to_cartesian(scan, seq.radar_mount, max_range)
    lidar_xy = None
    note = "radar only (no lidar)"
    if seq.has_lidar:
        k = seq.nearest_lidar(frame)
        pts = seq.lidar_scan(k)
        dz = pts[:, 2] - seq.radar_mount.z  # drop the road surface: it hides the walls
        keep = (np.abs(pts[:, :2]).max(axis=1) <= max_range) & (dz >= z_min) & (dz <= z_max)
        lidar_xy = pts[keep, :2]
        dt = (int(seq.lidar_timestamps[k]) - int(seq.timestamps[frame])) / 1e3
        note = f"lidar scan {k} ({dt:+.0f} ms, {len(lidar_xy)} pts)"
    title = f"{seq.layout} {seq.name}  frame {frame}  t={scan.timestamp} us\n{note}"
    draw_frame(img, lidar_xy, max_range, title, out)
    console.print(f"wrote {out}: frame {frame}, {note}")


def register(app: typer.Typer) -> None:
    app.command("show", help=reflow(show_command.__doc__))(show_command)
