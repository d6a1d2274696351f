"""The `radar2lidar` command: one typer app; each command lives in its own module."""

from __future__ import annotations

import importlib

import typer

from radar2lidar import __version__

app = typer.Typer(
    name="radar2lidar",
    help="Heterogeneous radar-to-lidar place recognition by joint learning (Yin et al. 2021).",
    rich_markup_mode="rich",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
)

# Pipeline order: data -> simulation -> preprocessing -> model -> evaluation -> demo.
COMMAND_MODULES = [
    "info",
    "show",
    "simulate",
    "prepare",
    "train",
    "embed",
    "evaluate",
    "localize",
    "sweep",
    "benchmark",
    "demo",
]

for _name in COMMAND_MODULES:
    importlib.import_module(f"radar2lidar.cli.cmd_{_name}").register(app)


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


if __name__ == "__main__":
    app()
