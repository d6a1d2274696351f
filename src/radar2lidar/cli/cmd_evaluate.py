"""radar2lidar evaluate: multi-session L2L, R2R, R2L retrieval against Scan Context and DiSCO."""

from __future__ import annotations

import typer

from radar2lidar.cli.common import coming


def register(app: typer.Typer) -> None:
    app.command("evaluate")(
        coming("evaluate", "multi-session L2L, R2R, R2L retrieval against Scan Context and DiSCO.")
    )
