"""radar2lidar evaluate: multi-session L2L, R2R, R2L, L2R retrieval vs Scan Context and DiSCO."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from radar2lidar.cli.common import (
    ConfigFileOption,
    PresetOption,
    SetOption,
    build_config,
    console,
    friendly_errors,
    reflow,
)


@friendly_errors
def evaluate_command(
    database: Annotated[
        Path, typer.Option("--database", help="Prepared map session (.npz).", exists=True)
    ],
    query: Annotated[
        Path, typer.Option("--query", help="Prepared query session (.npz).", exists=True)
    ],
    out: Annotated[Path, typer.Option("--out", help="Results directory.")],
    checkpoint: Annotated[
        Path | None,
        typer.Option("--checkpoint", help="Joint training run (row 'Joint').", exists=True),
    ] = None,
    disco_radar: Annotated[
        Path | None, typer.Option("--disco-radar", help="DiSCO radar run.", exists=True)
    ] = None,
    disco_lidar: Annotated[
        Path | None, typer.Option("--disco-lidar", help="DiSCO lidar run.", exists=True)
    ] = None,
    loop_closure: Annotated[
        bool,
        typer.Option(
            "--loop-closure", help="Also run single-session loop closure on the query session."
        ),
    ] = False,
    figures: Annotated[bool, typer.Option(help="Write the PNG figures.")] = True,
    preset: PresetOption = "paper",
    config: ConfigFileOption = None,
    overrides: SetOption = None,
    progress: Annotated[bool, typer.Option(help="Log each step.")] = True,
) -> None:
    """Place recognition of a query session against a database session, paper-style.

    Tasks: L2L, R2R, R2L (radar queries against lidar submaps: the main one) and L2R.

    Scan Context always runs; DiSCO where its runs cover the task (R2R needs --disco-radar,
    L2L --disco-lidar, R2L and L2R both); Joint when --checkpoint is given.

    Writes OUT/metrics.json (recall@1 under both denominators, recall@1..25, recall@1 %,
    PR max F1 and AUC), OUT/results.md (the paper's tables) and PNG figures (PR curves,
    similarity matrices, top-1 matches, a case study, detected loops); prints the tables.

    --loop-closure also matches the query session against itself, ignoring the most recent
    evaluation.loop_exclusion_frames frames.

    [bold]Example[/]:

        radar2lidar evaluate --checkpoint runs/joint --database s1.npz --query s2.npz --out res
    """
    from radar2lidar.pipelines.evaluate import evaluate
    from radar2lidar.pipelines.report import rich_tables

    cfg = build_config(preset, config, overrides)
    metrics = evaluate(
        database,
        query,
        out,
        cfg.evaluation,
        progress=progress,
        loop_closure=loop_closure,
        figures=figures,
        runs={"joint": checkpoint, "disco-radar": disco_radar, "disco-lidar": disco_lidar},
    )
    cfg.save(out / "config.yaml")  # the full settings this evaluation ran with
    for table in rich_tables(metrics):
        console.print(table)
    console.print(f"[green]wrote[/] {out / 'metrics.json'}, {out / 'results.md'}")


def register(app: typer.Typer) -> None:
    app.command("evaluate", help=reflow(evaluate_command.__doc__))(evaluate_command)
