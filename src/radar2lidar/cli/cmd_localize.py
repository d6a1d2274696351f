"""radar2lidar localize: localise radar queries in a lidar map database."""

from __future__ import annotations

import typer

from radar2lidar.cli.common import coming


def register(app: typer.Typer) -> None:
    app.command("localize")(coming("localize", "localise radar queries in a lidar map database."))
