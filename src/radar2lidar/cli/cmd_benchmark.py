"""radar2lidar benchmark: the paper's protocol on real maps and real trajectories."""

from __future__ import annotations

import typer

from radar2lidar.cli.common import coming


def register(app: typer.Typer) -> None:
    app.command("benchmark")(
        coming("benchmark", "the paper's protocol on real maps and real trajectories.")
    )
