"""radar2lidar demo: the whole mission in one command."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from radar2lidar.cli.common import (
    ConfigOption,
    PresetOption,
    SetOption,
    build_config,
    console,
    friendly_errors,
    print_results,
    reflow,
)


@friendly_errors
def demo_command(
    out: Annotated[
        Path, typer.Option("--out", help="Directory for everything the demo writes.")
    ] = Path("demo_out"),
    preset: PresetOption = "cpu",
    config: ConfigOption = None,
    overrides: SetOption = None,
    progress: Annotated[  # the flag users type is --quiet (it turns progress off)
        bool,
        typer.Option(" /--quiet", help="Show no progress on stderr.", show_default=False),
    ] = True,
) -> None:
    """Simulate a town (a map session and a query session), prepare both, train the joint
    model and the two DiSCO models, run Scan Context, evaluate every method on every task, and
    print the paper-style tables. Re-running on the same --out resumes where it stopped.

    [bold]Example[/]:

        radar2lidar demo --out demo_out
    """
    from radar2lidar.pipelines.demo import run_demo

    cfg = build_config(preset, config, overrides)
    t0 = time.perf_counter()
    metrics = run_demo(out, cfg, progress=progress, log=console.print)
    print_results(metrics)
    console.print(
        f"[green]demo finished in {time.perf_counter() - t0:.0f} s[/]; "
        f"tables in {out / 'results' / 'results.md'}, figures in {out / 'results'}"
    )


def register(app: typer.Typer) -> None:
    app.command("demo", help=reflow(demo_command.__doc__))(demo_command)
