"""radar2lidar sweep: recall@1 against the distance threshold, the margin and the variant."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from radar2lidar.cli.common import (
    ConfigFileOption,
    PresetOption,
    SetOption,
    build_config,
    console,
    friendly_errors,
    reflow,
)

sweep_app = typer.Typer(
    help="Parameter sweeps of the paper's Fig. 4: distance threshold, margin, variant.",
    rich_markup_mode="rich",
    no_args_is_help=True,
)

DatabaseOption = Annotated[
    Path, typer.Option("--database", help="Prepared map session (.npz).", exists=True)
]
QueryOption = Annotated[
    Path, typer.Option("--query", help="Prepared query session (.npz).", exists=True)
]
OutOption = Annotated[Path, typer.Option("--out", help="Directory for the CSV and PNG.")]
TrainOption = Annotated[
    list[Path],
    typer.Option("--train", help="Prepared training sequence(s); repeat it.", exists=True),
]
ValuesOption = Annotated[
    str | None, typer.Option("--values", help="Comma-separated values (default: the paper's).")
]


def _print(rows: list[dict], key: str) -> None:
    """Recall@1 (%) with methods and tasks as rows and the swept values as columns."""
    from radar2lidar.pipelines.report import METHOD_NAMES

    values = list(dict.fromkeys(r[key] for r in rows))
    table = Table(title=f"recall@1 (%), all queries, against {key}", title_justify="left")
    table.add_column("method / task", style="bold")
    for v in values:
        table.add_column(f"{v:g}" if isinstance(v, float) else str(v), justify="right")
    cells: dict[str, dict] = {}
    for r in rows:
        name = f"{METHOD_NAMES.get(r['method'], r['method'])} {r['task']}"
        cells.setdefault(name, {})[r[key]] = f"{100 * r['recall_at_1']:.1f}"
    for name, by_value in cells.items():
        table.add_row(name, *(by_value.get(v, "–") for v in values))
    console.print(table)


@friendly_errors
def distance_command(
    database: DatabaseOption,
    query: QueryOption,
    out: OutOption,
    checkpoint: Annotated[
        Path | None, typer.Option("--checkpoint", help="Joint training run.", exists=True)
    ] = None,
    disco_radar: Annotated[Path | None, typer.Option("--disco-radar", exists=True)] = None,
    disco_lidar: Annotated[Path | None, typer.Option("--disco-lidar", exists=True)] = None,
    values: ValuesOption = None,
    preset: PresetOption = "paper",
    config: ConfigFileOption = None,
    overrides: SetOption = None,
    progress: Annotated[bool, typer.Option(help="Log each step.")] = True,
) -> None:
    """Recall@1 of every method and task for d from 1 to 10 m (Fig. 4A); no training needed.

    Writes OUT/sweep_distance.csv and OUT/sweep_distance.png.

    [bold]Example[/]:

        radar2lidar sweep distance --checkpoint runs/joint --database s1.npz --query s2.npz --out sw
    """
    from radar2lidar.pipelines.sweeps import sweep_distance

    cfg = build_config(preset, config, overrides)
    dists = [float(v) for v in values.split(",")] if values else None
    rows = sweep_distance(
        database,
        query,
        out,
        cfg.evaluation,
        distances=dists,
        progress=progress,
        runs={"joint": checkpoint, "disco-radar": disco_radar, "disco-lidar": disco_lidar},
    )
    cfg.save(out / "config.yaml")
    _print(rows, "distance_m")


def _training_sweep(
    parameter, train, database, query, out, values, preset, config, overrides, progress
) -> None:
    from radar2lidar.pipelines.sweeps import sweep_training

    cfg = build_config(preset, config, overrides)
    parsed = None
    if values:
        items = [v.strip() for v in values.split(",") if v.strip()]
        parsed = [float(v) for v in items] if parameter == "margin" else items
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
    config: ConfigFileOption = None,
    overrides: SetOption = None,
    progress: Annotated[bool, typer.Option(help="Show training progress.")] = True,
) -> None:
    """Train a joint model for each triplet margin m in {0.5, 1, 1.5, 2} and score it (Fig. 4B).

    Runs go to OUT/runs/margin_M (an interrupted sweep resumes them).

    Writes OUT/sweep_margin.csv and OUT/sweep_margin.png.

    [bold]Example[/]:

        radar2lidar sweep margin --preset cpu --train a.npz --database b.npz --query c.npz --out sw
    """
    _training_sweep(
        "margin", train, database, query, out, values, preset, config, overrides, progress
    )


@friendly_errors
def variant_command(
    train: TrainOption,
    database: DatabaseOption,
    query: QueryOption,
    out: OutOption,
    values: ValuesOption = None,
    preset: PresetOption = "paper",
    config: ConfigFileOption = None,
    overrides: SetOption = None,
    progress: Annotated[bool, typer.Option(help="Show training progress.")] = True,
) -> None:
    """Train the shared, separate and separate-transform variants and score each (Fig. 4C).

    Runs go to OUT/runs/variant_V (an interrupted sweep resumes them).

    Writes OUT/sweep_variant.csv and OUT/sweep_variant.png.

    [bold]Example[/]:

        radar2lidar sweep variant --preset cpu --train a.npz --database b.npz --query c.npz --out sw
    """
    _training_sweep(
        "variant", train, database, query, out, values, preset, config, overrides, progress
    )


for _name, _fn in (
    ("distance", distance_command),
    ("margin", margin_command),
    ("variant", variant_command),
):
    sweep_app.command(_name, help=reflow(_fn.__doc__))(_fn)


def register(app: typer.Typer) -> None:
    app.add_typer(sweep_app, name="sweep")
