"""The `radar2lidar` command: one typer app; each command lives in its own module."""

from __future__ import annotations

import typer

from radar2lidar import __version__
from radar2lidar.allocator import keep_freed_memory
from radar2lidar.cli import (
    cmd_align,
    cmd_benchmark,
    cmd_database,
    cmd_demo,
    cmd_embed,
    cmd_evaluate,
    cmd_export,
    cmd_info,
    cmd_localize,
    cmd_prepare,
    cmd_pretrain,
    cmd_show,
    cmd_simulate,
    cmd_sweep,
    cmd_train,
)

app = typer.Typer(
    name="radar2lidar",
    help="Heterogeneous radar-to-lidar place recognition by joint learning (Yin et al. 2021).",
    rich_markup_mode="rich",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
)

# Pipeline order: data -> simulation -> preprocessing -> model -> evaluation -> demo.
cmd_info.register(app)
cmd_show.register(app)
cmd_align.register(app)
cmd_simulate.register(app)
cmd_prepare.register(app)
cmd_database.register(app)
cmd_train.register(app)
cmd_pretrain.register(app)
cmd_embed.register(app)
cmd_export.register(app)
cmd_evaluate.register(app)
cmd_localize.register(app)
cmd_sweep.register(app)
cmd_benchmark.register(app)
cmd_demo.register(app)


def _version(value: bool) -> None:
    if value:
        typer.echo(__version__)
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """radar2lidar: recognise places in a lidar map from a spinning FMCW radar."""
    keep_freed_memory()


if __name__ == "__main__":
    app()
