"""radar2lidar prepare: build lidar submaps and radar/lidar scan contexts into a prepared store."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from radar2lidar.cli.common import (
    ConfigOption,
    PresetOption,
    ProgressOption,
    SetOption,
    build_config,
    console,
    err_console,
    friendly_errors,
    reflow,
)
from radar2lidar.errors import ConfigError


@friendly_errors
def prepare_command(
    dataset_dirs: Annotated[
        list[Path],
        typer.Argument(help="One or more sequence folders (Oxford, MulRan, Boreas or simulated)."),
    ],
    out: Annotated[Path, typer.Option("--out", help="Folder for the prepared .npz files.")],
    workers: Annotated[
        int, typer.Option("--workers", min=1, help="Worker processes (frame chunks).")
    ] = 1,
    skip_bad_frames: Annotated[
        bool,
        typer.Option(
            "--skip-bad-frames", help="Drop unreadable frames or frames with no lidar nearby."
        ),
    ] = False,
    preset: PresetOption = "paper",
    config: ConfigOption = None,
    overrides: SetOption = None,
    progress: ProgressOption = True,
) -> None:
    """Turn each sequence into [bold]OUT/<name>.npz[/]: timestamps, poses, radar and lidar
    scan contexts (rings x sectors, paper Sec. 3.1-3.2) and the representation config, with
    [bold]OUT/<name>.yaml[/] beside it.

    Lidar submaps follow Algorithm 1 (windows of r_max / theta_max around each radar pose).
    Work is done in chunks: an interrupted run resumes from its finished chunks, re-running
    with the same config does nothing, and a changed config recomputes.

    [bold]Examples[/]:

        radar2lidar prepare sim/session_01 sim/session_02 --out prepared --workers 2

        radar2lidar prepare data/KAIST01 --out prepared --set representation.blank_rings=1
    """
    from radar2lidar.preprocessing.prepare import prepare_sequence

    cfg = build_config(preset, config, overrides).representation
    names = [d.resolve().name for d in dataset_dirs]
    for d, name in zip(dataset_dirs, names, strict=True):
        if names.count(name) > 1:
            raise ConfigError(
                f"{d}: two sequences named {name!r} would both write {out / name}.npz; "
                "prepare them into different --out folders"
            )
    for d in dataset_dirs:
        try:
            path = prepare_sequence(
                d,
                out,
                cfg,
                workers=workers,
                skip_bad_frames=skip_bad_frames,
                progress=progress,
                log=console.print,
            )
        except KeyboardInterrupt:
            err_console.print(
                f"[yellow]interrupted[/]: finished chunks of {d} are kept in {out}; "
                "run the same command again to resume"
            )
            raise typer.Exit(130) from None
        console.print(f"[green]ready[/] {path}")


def register(app: typer.Typer) -> None:
    app.command("prepare", help=reflow(prepare_command.__doc__))(prepare_command)
