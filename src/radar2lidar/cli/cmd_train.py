"""radar2lidar train: train the joint model (or a DiSCO baseline) on prepared sequences."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from radar2lidar.cli.common import (
    ConfigOption,
    PresetOption,
    ProgressOption,
    SetOption,
    TrainOption,
    build_config,
    check_choice,
    console,
    fields,
    friendly_errors,
    reflow,
)
from radar2lidar.vocabulary import TRAINING_METHODS


@friendly_errors
def train_command(
    train: TrainOption,
    out: Annotated[Path, typer.Option("--out", help="Run directory to create (or resume).")],
    method: Annotated[
        str | None,
        typer.Option("--method", help=f"{' | '.join(TRAINING_METHODS)} (default: config)."),
    ] = None,
    resume: Annotated[
        bool, typer.Option("--resume", help="Continue the run in --out from its last epoch.")
    ] = False,
    preset: PresetOption = "paper",
    config: ConfigOption = None,
    overrides: SetOption = None,
    progress: ProgressOption = True,
) -> None:
    """Train the shared U-Net with the joint triplet loss, or a single-sensor DiSCO baseline.

    Writes RUN/config.yaml, RUN/metrics.csv, RUN/loss_curve.png and a checkpoint per epoch.

    Checkpoints (RUN/checkpoints/epoch_NNNN) hold safetensors weights, optimizer and RNG state.

    Under torchrun it trains data-parallel: training.batch_size is the whole batch, split over
    the processes (README, "Training on several GPUs or machines").

    With model.members=M it trains M networks as one model, seeds training.seed, + 1, ...: each
    an ordinary run under RUN/members/seed_S, one after another, joined into RUN's checkpoint.

    [bold]Example[/]:

        radar2lidar train --preset cpu --train prep/s1.npz --train prep/s2.npz --out runs/joint

        torchrun --nproc-per-node 4 -m radar2lidar train --train prep/s1.npz --out runs/joint
    """
    from radar2lidar.training.distributed import main_process
    from radar2lidar.training.trainer import train as run_training

    if method is not None:
        check_choice(method, TRAINING_METHODS, "--method")
    cfg = build_config(preset, config, [*(overrides or []), *fields("training", method=method)])
    main = main_process()  # under torchrun, rank 0 alone reports
    if main:
        members = cfg.model.members
        console.print(
            f"training [bold]{cfg.training.method}[/] ({cfg.model.variant}, width "
            f"{cfg.model.base_channels}{f', {members} members' if members > 1 else ''}) on "
            f"{len(train)} sequence(s) -> {out}"
        )
    run = run_training(cfg, train, out, resume=resume, progress=progress)
    if main:
        console.print(f"[green]done[/]: {run}")


def register(app: typer.Typer) -> None:
    app.command("train", help=reflow(train_command.__doc__))(train_command)
