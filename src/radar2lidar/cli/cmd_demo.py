"""radar2lidar demo: the whole mission in one command."""

from __future__ import annotations

import typer

from radar2lidar.cli.common import coming


def register(app: typer.Typer) -> None:
    app.command("demo")(
        coming(
            "demo",
            "simulate, prepare, train, evaluate and report, on a fresh machine, in one command.",
        )
    )
