"""radar2lidar simulate: multi-session simulated drives."""

from __future__ import annotations

import typer

from radar2lidar.cli.common import coming


def register(app: typer.Typer) -> None:
    app.command("simulate")(
        coming(
            "simulate",
            "simulate multi-session radar and lidar drives in the real datasets' layouts.",
        )
    )
