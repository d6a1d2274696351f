"""radar2lidar embed: compute radar and lidar signatures for every frame of a prepared sequence."""

from __future__ import annotations

import typer

from radar2lidar.cli.common import coming


def register(app: typer.Typer) -> None:
    app.command("embed")(
        coming(
            "embed", "compute radar and lidar signatures for every frame of a prepared sequence."
        )
    )
