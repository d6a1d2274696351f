"""radar2lidar pretrain: the recipe of the shipped pretrained model, from simulation alone."""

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
    reflow,
)


@friendly_errors
def pretrain_command(
    out: Annotated[Path, typer.Option("--out", help="Directory for everything it writes.")] = Path(
        "runs/sim2real"
    ),
    preset: PresetOption = "sim2real",
    config: ConfigOption = None,
    overrides: SetOption = None,
    progress: Annotated[
        bool, typer.Option(" /--quiet", help="Show no progress on stderr.", show_default=False)
    ] = True,
) -> None:
    """Simulate simulation.towns procedural towns (simulation.sessions drives each), prepare
    them, and train one joint model on all of them, each town its own world. Nothing real is
    trained on. Writes OUT/run (the training run) and OUT/PRESET, the folder the package ships
    as its pretrained model (config, weights, model_card.json with the weights' SHA-256).
    Re-running on the same --out resumes where it stopped.

    [bold]Example[/] (the shipped model; about 40 minutes on 2 cores):

        radar2lidar pretrain --preset sim2real --out runs/sim2real
    """
    from radar2lidar.pipelines.pretrain import run_pretraining

    cfg = build_config(preset, config, overrides)
    t0 = time.perf_counter()
    card = run_pretraining(out, cfg, progress=progress, log=console.print)
    console.print(
        f"[green]pretrained in {time.perf_counter() - t0:.0f} s[/]: {out / cfg.preset} "
        f"(sha256 {card['sha256'][:16]}...), trained on {card['trained_on']}"
    )


def register(app: typer.Typer) -> None:
    app.command("pretrain", help=reflow(pretrain_command.__doc__))(pretrain_command)
