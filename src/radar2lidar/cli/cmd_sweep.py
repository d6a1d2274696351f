"""radar2lidar sweep: recall@1 against the distance threshold, the margin and the variant."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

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
    TrainOption,
    build_config,
    command_group,
    console,
    friendly_errors,
    reflow,
    training_runs,
)
from radar2lidar.vocabulary import METHODS

if TYPE_CHECKING:
    from radar2lidar.config import Radar2LidarConfig

OutOption = Annotated[Path, typer.Option("--out", help="Directory for the CSV and PNG.")]
ValuesOption = Annotated[
    str | None, typer.Option("--values", help="Comma-separated values (default: the paper's).")
]


def _values(text: str | None) -> list[str] | None:
    """The --values list, or None for the paper's values."""
    return [v.strip() for v in text.split(",") if v.strip()] if text else None


def _print(rows: list[dict], key: str) -> None:
    """Recall@1 (%) with methods and tasks as rows and the swept values as columns."""
    from radar2lidar.pipelines.report import rich_table

    values = list(dict.fromkeys(r[key] for r in rows))
    cells: dict[str, dict] = {}
    for r in rows:
        name = f"{METHODS.get(r['method'], r['method'])} {r['task']}"
        cells.setdefault(name, {})[r[key]] = f"{100 * r['recall_at_1']:.1f}"
    columns = ["method / task", *(f"{v:g}" if isinstance(v, float) else str(v) for v in values)]
    table_rows = [[name, *(by.get(v, "–") for v in values)] for name, by in cells.items()]
    console.print(rich_table(f"recall@1 (%), all queries, against {key}", columns, table_rows))


@friendly_errors
def distance_command(
    database: DatabaseOption,
    query: QueryOption,
    out: OutOption,
    checkpoint: CheckpointOption = None,
    disco_radar: DiscoRadarOption = None,
    disco_lidar: DiscoLidarOption = None,
    values: ValuesOption = None,
    preset: PresetOption = "paper",
    config: ConfigOption = None,
    overrides: SetOption = None,
    progress: ProgressOption = True,
) -> None:
    """Recall@1 of every method and task for d from 1 to 10 m (Fig. 4A); no training needed.

    Writes OUT/sweep_distance.csv and OUT/sweep_distance.png.

    [bold]Example[/]:

        radar2lidar sweep distance --checkpoint runs/joint --database s1.npz --query s2.npz --out sw
    """
    from radar2lidar.pipelines.sweeps import sweep_distance

    cfg = build_config(preset, config, overrides)
    items = _values(values)
    rows = sweep_distance(
        database,
        query,
        out,
        cfg.evaluation,
        distances=None if items is None else [float(v) for v in items],
        progress=progress,
        runs=training_runs(checkpoint, disco_radar, disco_lidar),
    )
    cfg.save(out / "config.yaml")
    _print(rows, "distance_m")


def _training_sweep(
    parameter: str,
    cfg: Radar2LidarConfig,
    train: list[Path],
    database: Path,
    query: Path,
    out: Path,
    values: str | None,
    progress: bool,
) -> None:
    """Train and score one joint model per value of `parameter` ('margin' or 'variant')."""
    from radar2lidar.pipelines.sweeps import sweep_training

    items = _values(values)
    parsed = [float(v) for v in items] if items and parameter == "margin" else items
    rows = sweep_training(
        parameter, cfg, train, database, query, out, values=parsed, progress=progress
    )
    cfg.save(out / "config.yaml")
    _print(rows, parameter)


@friendly_errors
def margin_command(
    train: TrainOption,
    database: DatabaseOption,
    query: QueryOption,
    out: OutOption,
    values: ValuesOption = None,
    preset: PresetOption = "paper",
    config: ConfigOption = None,
    overrides: SetOption = None,
    progress: ProgressOption = True,
) -> None:
    """Train a joint model for each triplet margin m in {0.5, 1, 1.5, 2} and score it (Fig. 4B).

    Runs go to OUT/runs/margin_M (an interrupted sweep resumes them).

    Writes OUT/sweep_margin.csv and OUT/sweep_margin.png.

    [bold]Example[/]:

        radar2lidar sweep margin --preset cpu --train a.npz --database b.npz --query c.npz --out sw
    """
    cfg = build_config(preset, config, overrides)
    _training_sweep("margin", cfg, train, database, query, out, values, progress)


@friendly_errors
def variant_command(
    train: TrainOption,
    database: DatabaseOption,
    query: QueryOption,
    out: OutOption,
    values: ValuesOption = None,
    preset: PresetOption = "paper",
    config: ConfigOption = None,
    overrides: SetOption = None,
    progress: ProgressOption = True,
) -> None:
    """Train the shared, separate and separate-transform variants and score each (Fig. 4C).

    Runs go to OUT/runs/variant_V (an interrupted sweep resumes them).

    Writes OUT/sweep_variant.csv and OUT/sweep_variant.png.

    [bold]Example[/]:

        radar2lidar sweep variant --preset cpu --train a.npz --database b.npz --query c.npz --out sw
    """
    cfg = build_config(preset, config, overrides)
    _training_sweep("variant", cfg, train, database, query, out, values, progress)


def register(app: typer.Typer) -> None:
    sweep = command_group(
        "Parameter sweeps of the paper's Fig. 4: distance threshold, margin, variant."
    )
    sweep.command("distance", help=reflow(distance_command.__doc__))(distance_command)
    sweep.command("margin", help=reflow(margin_command.__doc__))(margin_command)
    sweep.command("variant", help=reflow(variant_command.__doc__))(variant_command)
    app.add_typer(sweep, name="sweep")
