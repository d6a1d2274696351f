"""radar2lidar show: draw a radar frame with its lidar, or a prepared frame's scan contexts."""

from __future__ import annotations

import typer

from radar2lidar.cli.common import coming


def register(app: typer.Typer) -> None:
    app.command("show")(
        coming("show", "draw a radar frame with its lidar, or a prepared frame's scan contexts.")
    )
