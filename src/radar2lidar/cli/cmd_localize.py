"""radar2lidar localize: localise radar queries in a lidar map database."""

from __future__ import annotations

import typer

from radar2lidar.cli.common import coming, friendly_errors, reflow


@friendly_errors
def localize_command() -> None:
    """(coming) localise radar queries in a lidar map database."""
    coming("localize", "localise radar queries in a lidar map database.")


def register(app: typer.Typer) -> None:
    app.command("localize", help=reflow(localize_command.__doc__))(localize_command)
