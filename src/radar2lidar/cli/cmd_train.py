"""radar2lidar train: train the joint model (or a DiSCO baseline) on prepared sequences."""

from __future__ import annotations

import typer

from radar2lidar.cli.common import coming


def register(app: typer.Typer) -> None:
    app.command("train")(
        coming("train", "train the joint model (or a DiSCO baseline) on prepared sequences.")
    )
