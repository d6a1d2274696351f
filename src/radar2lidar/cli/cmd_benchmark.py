"""radar2lidar benchmark: the paper's protocol on real maps and real multi-session drives."""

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

benchmark_app = typer.Typer(
    help="The paper's protocol on real maps and real drives, with simulated sensors.",
    no_args_is_help=True,
)

MaxKm = Annotated[
    float | None,
    typer.Option("--max-km", help="Drive only the first KM of each trajectory (all: omit)."),
]
Stride = Annotated[int, typer.Option("--stride", help="Use every k-th pose of the drives.")]


def _print(metrics: dict, title: str) -> None:
    from radar2lidar.pipelines.report import rich_tables

    console.rule(f"[bold]{title}")
    for table in rich_tables(metrics):
        console.print(table)


@friendly_errors
def paper(
    maps: Annotated[
        Path, typer.Option("--maps", help="Folder with oxford/ and kaist/ maps.", exists=True)
    ] = Path("../shared/real/maps"),
    out: Annotated[Path, typer.Option("--out", help="Output directory.")] = Path("paper_bench"),
    max_km: MaxKm = 2.0,
    stride: Stride = 2,
    train_fraction: Annotated[
        float, typer.Option(help="Share of seq01 (from its start) used for training.")
    ] = 0.5,
    preset: PresetOption = "cpu",
    config: ConfigFileOption = None,
    overrides: SetOption = None,
) -> None:
    """Re-drive real Oxford seq01 and seq07 in the real Oxford lidar map with simulated radar
    and lidar; train on the first part of seq01; evaluate the rest of seq01 (database) against
    the same stretch of seq07 (query); then KAIST 02 (database) against KAIST 01 (query) with
    the same models, as the paper's generalisation test. Prints the Table 3 / Table 4 layout.

    [bold]Example[/]:

        radar2lidar benchmark paper --maps ../shared/real/maps --out paper_bench --preset cpu
    """
    from radar2lidar.pipelines.paper_protocol import run_paper_protocol

    cfg = build_config(preset, config, [f"simulation.stride={stride}", *(overrides or [])])
    res = run_paper_protocol(
        maps, out, cfg, max_km=max_km, train_fraction=train_fraction, log=console.print
    )
    _print(res["oxford"], f"Table 3: Oxford seq01 (database) vs seq07 (query), preset {preset}")
    _print(res["kaist"], f"Table 4: KAIST 02 (database) vs 01 (query), not retrained, {preset}")


@friendly_errors
def map_benchmark(
    map_yaml: Annotated[Path, typer.Option("--map", help="map.yaml of the world.", exists=True)],
    database: Annotated[Path, typer.Option("--database", help="Pose file of the map drive.")],
    query: Annotated[Path, typer.Option("--query", help="Pose file of the query drive.")],
    out: Annotated[Path, typer.Option("--out", help="Output directory.")] = Path("map_bench"),
    checkpoint: Annotated[
        Path | None, typer.Option("--checkpoint", help="Joint run to evaluate.", exists=True)
    ] = None,
    max_km: MaxKm = None,
    stride: Stride = 2,
    preset: PresetOption = "cpu",
    config: ConfigFileOption = None,
    overrides: SetOption = None,
) -> None:
    """Any map and pair of drives: simulate both, prepare, evaluate every method. Without
    --checkpoint it first trains all methods on the database drive, and says so.

    [bold]Example[/]:

        radar2lidar benchmark map --map kaist/map.yaml --database kaist/poses_kaist02.txt
        --query kaist/poses_kaist01.txt --checkpoint runs/joint
    """
    from radar2lidar.pipelines.paper_protocol import run_map_benchmark

    cfg = build_config(preset, config, [f"simulation.stride={stride}", *(overrides or [])])
    metrics = run_map_benchmark(
        map_yaml,
        database,
        query,
        out,
        cfg,
        checkpoint=checkpoint,
        max_km=max_km,
        log=console.print,
    )
    title = f"{database.stem} (database) vs {query.stem} (query), preset {preset}"
    if metrics["trained_on_database"]:
        title = "trained on the database drive (its places were seen in training): " + title
    _print(metrics, title)


paper.__doc__ = reflow(paper.__doc__)
map_benchmark.__doc__ = reflow(map_benchmark.__doc__)
benchmark_app.command("paper")(paper)
benchmark_app.command("map")(map_benchmark)


def register(app: typer.Typer) -> None:
    app.add_typer(benchmark_app, name="benchmark")
