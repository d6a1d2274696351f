"""Shared CLI plumbing: the console, the options several commands share, config building and
friendly error reporting.

Kept cheap to import (no config, numpy or torch here): `radar2lidar --help` imports every
command module, and each command imports what it needs inside its function.
"""

from __future__ import annotations

import errno
import functools
import inspect
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, TypeVar

import typer
from rich.console import Console
from rich.markup import escape

from radar2lidar.errors import Radar2LidarError

if TYPE_CHECKING:
    from radar2lidar.config import Radar2LidarConfig

console = Console()
err_console = Console(stderr=True)

F = TypeVar("F", bound=Callable[..., Any])

# --- options shared by two or more commands (defaults stay with each command) ---

PresetOption = Annotated[
    str,
    typer.Option(
        "--preset",
        help="Settings preset: 'paper' (published), 'cpu' (2 cores) or 'sim2real' (the "
        "pretrained model's recipe).",
    ),
]
ConfigOption = Annotated[
    Path | None, typer.Option("--config", help="YAML file overriding the preset.", exists=True)
]
SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override one field, e.g. --set training.epochs=3 (repeatable)."),
]
StrideOption = Annotated[int, typer.Option("--stride", help="Use every k-th pose of the drives.")]
ProgressOption = Annotated[
    bool,
    typer.Option("--progress/--no-progress", help="Show progress on stderr."),
]
TrainOption = Annotated[
    list[Path],
    typer.Option(
        "--train", help="Prepared training sequence(s) of one place; repeat it.", exists=True
    ),
]
RayOption = Annotated[
    bool,
    typer.Option(
        "--ray",
        help="Run the work as Ray tasks on a local Ray instance (needs the 'cluster' extra: "
        "pip install 'radar2lidar\\[cluster]').",
    ),
]
RayAddressOption = Annotated[
    str | None,
    typer.Option(
        "--ray-address",
        help="Join the running Ray cluster at this address (auto, HOST:PORT or ray://HOST:PORT) "
        "instead of starting one; implies --ray. Every node must see the same paths.",
    ),
]
DatabaseOption = Annotated[
    Path, typer.Option("--database", help="Prepared map session (.npz).", exists=True)
]
QueryOption = Annotated[
    Path, typer.Option("--query", help="Prepared query session (.npz).", exists=True)
]
CheckpointOption = Annotated[
    Path | None,
    typer.Option(
        "--checkpoint", help="Joint training run (or one of its epoch directories).", exists=True
    ),
]
DiscoRadarOption = Annotated[
    Path | None,
    typer.Option(
        "--disco-radar",
        help="DiSCO radar training run (or one of its epoch directories).",
        exists=True,
    ),
]
DiscoLidarOption = Annotated[
    Path | None,
    typer.Option(
        "--disco-lidar",
        help="DiSCO lidar training run (or one of its epoch directories).",
        exists=True,
    ),
]


def training_runs(
    checkpoint: Path | None, disco_radar: Path | None, disco_lidar: Path | None
) -> dict[str, Path | None]:
    """The --checkpoint, --disco-radar and --disco-lidar runs keyed by training method."""
    return {"joint": checkpoint, "disco-radar": disco_radar, "disco-lidar": disco_lidar}


def fields(section: str, **values: Any) -> list[str]:
    """`--set`-style overrides `section.name=value` for the options that were given (not None)."""
    return [f"{section}.{name}={value}" for name, value in values.items() if value is not None]


def build_config(
    preset: str, config: Path | None, overrides: Iterable[str] | None
) -> Radar2LidarConfig:
    from radar2lidar.config import load_config

    return load_config(preset, config, list(overrides or []))


def check_choice(value: str, choices: Iterable[str], option: str) -> None:
    """Reject a value outside `choices` as a bad `option` (exit code 2, no traceback)."""
    choices = tuple(choices)
    if value not in choices:
        raise typer.BadParameter(f"{value!r} is not one of {', '.join(choices)}", param_hint=option)


def parse_counts(text: str | None, flag: str) -> list[int]:
    """'0,1000,10000' -> [0, 1000, 10000]; a one-line error for anything else."""
    if not text:
        return []
    try:
        counts = [int(part) for part in text.split(",")]
    except ValueError:
        raise typer.BadParameter(
            f"{text!r}: comma-separated whole numbers", param_hint=flag
        ) from None
    if min(counts) < 0:
        raise typer.BadParameter(f"{text!r}: counts cannot be negative", param_hint=flag)
    return counts


def print_results(metrics: dict, title: str | None = None) -> None:
    """The paper-style result tables of an evaluation, under a rule with `title` if given."""
    from radar2lidar.pipelines.report import rich_tables

    if title is not None:
        console.rule(f"[bold]{title}")
    for table in rich_tables(metrics):
        console.print(table)


def command_group(help: str) -> typer.Typer:
    """A sub-app (`radar2lidar GROUP COMMAND`) with the same help settings as the main app."""
    return typer.Typer(help=help, rich_markup_mode="rich", no_args_is_help=True)


# a full disk, a quota, a read-only or failing file system: the user's to fix, not a bug
DISK_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EIO, errno.EFBIG})


def friendly_errors(fn: F) -> F:
    """Turn our own errors, and a full or failing disk, into one red line and exit code 2,
    instead of a traceback."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except Radar2LidarError as e:
            err_console.print(f"[bold red]error:[/] {escape(str(e))}")  # [..] is no markup
            raise typer.Exit(2) from e
        except OSError as e:
            if e.errno not in DISK_ERRNOS:
                raise
            where = e.filename or "the output"
            err_console.print(
                f"[bold red]error:[/] {where}: {e.strerror}; outputs are written atomically, so "
                "nothing half-written was kept: make room and run again"
            )
            raise typer.Exit(2) from e

    return wrapper  # type: ignore[return-value]


def reflow(doc: str | None) -> str:
    """Join a docstring's wrapped lines into paragraphs (rich help keeps single newlines),
    leaving indented example lines as they are."""
    paragraphs = inspect.cleandoc(doc or "").split("\n\n")
    out = []
    for para in paragraphs:
        lines = para.splitlines()
        out.append("\n".join(lines) if lines and lines[0].startswith(" ") else " ".join(lines))
    summary, *rest = out
    if not rest:
        return summary
    # Typer dedents the paragraphs after the summary as one docstring, whose first line does not
    # count: with only "Example:" unindented, the examples would lose their indent. A leading
    # blank line (which typer drops) makes "Example:" count.
    return summary + "\n\n\n" + "\n\n".join(rest)
