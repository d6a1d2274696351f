"""radar2lidar evaluate: multi-session L2L, R2R, R2L, L2R retrieval against every baseline."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from radar2lidar.cli.common import (
    CheckpointOption,
    ConfigOption,
    DatabaseOption,
    DiscoLidarOption,
    DiscoRadarOption,
    PresetOption,
    ProgressOption,
    QueryOption,
    SetOption,
    build_config,
    console,
    friendly_errors,
    print_results,
    reflow,
    training_runs,
)


@friendly_errors
def evaluate_command(
    database: DatabaseOption,
    query: QueryOption,
    out: Annotated[Path, typer.Option("--out", help="Results directory.")],
    checkpoint: CheckpointOption = None,
    disco_radar: DiscoRadarOption = None,
    disco_lidar: DiscoLidarOption = None,
    loop_closure: Annotated[
        bool,
        typer.Option(
            "--loop-closure", help="Also run single-session loop closure on the query session."
        ),
    ] = False,
    figures: Annotated[bool, typer.Option(help="Write the PNG figures.")] = True,
    preset: PresetOption = "paper",
    config: ConfigOption = None,
    overrides: SetOption = None,
    progress: ProgressOption = True,
) -> None:
    """Place recognition of a query session against a database session, paper-style.

    Tasks: L2L, R2R, R2L (radar queries against lidar submaps: the main one) and L2R.

    Scan Context always runs, twice: as the paper runs it (top-1 among 1 % ring-key
    candidates) and exhaustive (every frame at every shift, the stronger baseline). DiSCO runs
    where its runs cover the task (R2R needs --disco-radar, L2L --disco-lidar, R2L and L2R
    both); Joint, "Joint + re-rank" (its signature's nearest frames, as many as the model's
    own model.rerank_candidates unless evaluation.rerank_candidates is set, re-ordered by
    embedding shift search, with a yaw estimate) and "Joint + exhaustive
    re-rank" (every frame scored by a coarse embedding correlation, its
    evaluation.exhaustive_candidates best shift-searched in full: what holds among many wrong
    places) with --checkpoint, or with the shipped pretrained model when none is given (and it
    fits the sessions' polar grid). Both re-rankings add evaluation.rerank_scan_context_weight
    times the candidates' Scan Context distance to the embeddings' (0 turns it off).

    Writes OUT/metrics.json (recall@1 under both denominators and at 1, 3, 5 and 10 m,
    recall@1..25, recall@1 %, the true place's median rank, PR max F1 and AUC, the re-rank's
    yaw error), OUT/results.md (the paper's tables) and PNG figures (PR curves,
    similarity matrices, top-1 matches, a case study, detected loops); prints the tables.

    --loop-closure also matches the query session against itself, ignoring the most recent
    evaluation.loop_exclusion_frames frames.

    [bold]Example[/]:

        radar2lidar evaluate --checkpoint runs/joint --database s1.npz --query s2.npz --out res
    """
    from radar2lidar.inference.pretrained import joint_run
    from radar2lidar.pipelines.evaluate import evaluate
    from radar2lidar.preprocessing.store import load_prepared

    cfg = build_config(preset, config, overrides)
    rep = load_prepared(database).config
    checkpoint = joint_run(checkpoint, (rep.rings, rep.sectors), log=console.print)
    metrics = evaluate(
        database,
        query,
        out,
        cfg.evaluation,
        progress=progress,
        loop_closure=loop_closure,
        figures=figures,
        runs=training_runs(checkpoint, disco_radar, disco_lidar),
    )
    cfg.save(out / "config.yaml")  # the full settings this evaluation ran with
    print_results(metrics)
    console.print(f"[green]wrote[/] {out / 'metrics.json'}, {out / 'results.md'}")


def register(app: typer.Typer) -> None:
    app.command("evaluate", help=reflow(evaluate_command.__doc__))(evaluate_command)
