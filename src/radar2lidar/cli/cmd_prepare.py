"""radar2lidar prepare: build lidar submaps and radar/lidar scan contexts into a prepared store."""

from __future__ import annotations

import typer

from radar2lidar.cli.common import coming


def register(app: typer.Typer) -> None:
    app.command("prepare")(
        coming(
            "prepare", "build lidar submaps and radar/lidar scan contexts into a prepared store."
        )
    )
