"""radar2lidar prepare: build lidar submaps and radar/lidar scan contexts into a prepared store."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated

import typer

from radar2lidar.cli.common import (
    ConfigOption,
    PresetOption,
    ProgressOption,
    RayAddressOption,
    RayOption,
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
        int | None,
        typer.Option(
            "--workers",
            min=1,
            help="Worker processes (frame chunks); with --ray, the local Ray instance's CPUs. "
            "Default: 1, or every core with --ray.",
            show_default=False,
        ),
    ] = None,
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
    ray: RayOption = False,
    ray_address: RayAddressOption = None,
) -> None:
    """Turn each sequence into [bold]OUT/<name>.npz[/]: timestamps, poses, radar and lidar
    scan contexts (rings x sectors, paper Sec. 3.1-3.2) and the representation config, with
    [bold]OUT/<name>.yaml[/] beside it.

    Lidar submaps follow Algorithm 1 (windows of r_max / theta_max around each radar pose).
    Work is done in chunks: an interrupted run resumes from its finished chunks, re-running
    with the same config does nothing, and a changed config recomputes. With --ray (or
    --ray-address) the chunks of every sequence run as Ray tasks, on a local instance or a
    cluster, and the files written are the same, byte for byte.

    [bold]Examples[/]:

        radar2lidar prepare sim/session_01 sim/session_02 --out prepared --workers 2

        radar2lidar prepare data/KAIST01 --out prepared --set representation.blank_rings=1

        radar2lidar prepare data/KAIST01 data/KAIST02 --out prepared --ray-address auto
    """
    from radar2lidar.cluster import ray_target
    from radar2lidar.preprocessing.prepare import prepare_sequence

    cfg = build_config(preset, config, overrides).representation
    names = [d.resolve().name for d in dataset_dirs]
    for d, name in zip(dataset_dirs, names, strict=True):
        if names.count(name) > 1:
            raise ConfigError(
                f"{d}: two sequences named {name!r} would both write {out / name}.npz; "
                "prepare them into different --out folders"
            )
    target = ray_target(ray, ray_address, workers)
    if target is not None:
        from radar2lidar.preprocessing.prepare_ray import prepare_on_ray

        address, cpus = target
        with _resumable(out, "the sequences"):
            paths = prepare_on_ray(
                dataset_dirs,
                out,
                cfg,
                address=address,
                cpus=cpus,
                skip_bad_frames=skip_bad_frames,
                progress=progress,
                log=console.print,
            )
        for path in paths:
            console.print(f"[green]ready[/] {path}")
        return
    for d in dataset_dirs:
        with _resumable(out, str(d)):
            path = prepare_sequence(
                d,
                out,
                cfg,
                workers=workers or 1,
                skip_bad_frames=skip_bad_frames,
                progress=progress,
                log=console.print,
            )
        console.print(f"[green]ready[/] {path}")


@contextlib.contextmanager
def _resumable(out: Path, what: str) -> Iterator[None]:
    """Ctrl-C: say that the finished chunks are kept and exit 130, without a traceback."""
    try:
        yield
    except KeyboardInterrupt:
        err_console.print(
            f"[yellow]interrupted[/]: finished chunks of {what} are kept in {out}; "
            "run the same command again to resume"
        )
        raise typer.Exit(130) from None


def register(app: typer.Typer) -> None:
    app.command("prepare", help=reflow(prepare_command.__doc__))(prepare_command)
