"""radar2lidar sweep: parameter sweeps: distance threshold, margin and architecture variants."""

from __future__ import annotations

import typer

from radar2lidar.cli.common import coming


def register(app: typer.Typer) -> None:
    app.command("sweep")(
        coming("sweep", "parameter sweeps: distance threshold, margin and architecture variants.")
    )
