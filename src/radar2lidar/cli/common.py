"""Shared CLI plumbing: the console, config options and friendly error reporting."""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer
from rich.console import Console

from radar2lidar.config import Radar2LidarConfig, load_config
from radar2lidar.errors import Radar2LidarError

console = Console()
err_console = Console(stderr=True)

F = TypeVar("F", bound=Callable[..., Any])

PresetOption = Annotated[
    str, typer.Option("--preset", help="Settings preset: 'paper' (published) or 'cpu' (2 cores).")
]
ConfigFileOption = Annotated[
    Path | None, typer.Option("--config", help="YAML file overriding the preset.", exists=True)
]
SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override one field, e.g. --set training.epochs=3 (repeatable)."),
]


def build_config(
    preset: str, config_file: Path | None, overrides: list[str] | None
) -> Radar2LidarConfig:
    return load_config(preset, config_file, overrides or [])


def friendly_errors(fn: F) -> F:
    """Turn our own errors into one red line and exit code 2, instead of a traceback."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except Radar2LidarError as e:
            err_console.print(f"[bold red]error:[/] {e}")
            raise typer.Exit(2) from e

    return wrapper  # type: ignore[return-value]


def coming(name: str, what: str) -> Callable[..., None]:
    """A reserved command that says what it will do once implemented."""

    def command() -> None:
        console.print(f"[yellow]radar2lidar {name}[/] is coming: {what}")

    command.__doc__ = f"(coming) {what}"
    return command


def reflow(doc: str | None) -> str:
    """Join a docstring's wrapped lines into paragraphs (rich help keeps single newlines),
    leaving indented example lines as they are."""
    paragraphs = inspect.cleandoc(doc or "").split("\n\n")
    out = []
    for para in paragraphs:
        lines = para.splitlines()
        out.append("\n".join(lines) if lines and lines[0].startswith(" ") else " ".join(lines))
    return "\n\n".join(out)
