"""radar2lidar info: detect a dataset's layout and print its frame counts, duration and length."""

from __future__ import annotations

import typer

from radar2lidar.cli.common import coming


def register(app: typer.Typer) -> None:
    app.command("info")(
        coming("info", "detect a dataset's layout and print its frame counts, duration and length.")
    )
