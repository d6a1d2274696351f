"""radar2lidar database: lidar places straight from a map, for `localize --database`."""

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
    friendly_errors,
    reflow,
)


@friendly_errors
def database_command(
    map_path: Annotated[
        Path,
        typer.Option(
            "--map",
            help="Lidar map: map.yaml, or a point cloud (.pcd, .ply, .las, .laz).",
            exists=True,
        ),
    ],
    out: Annotated[Path, typer.Option("--out", help="The database file to write (.npz).")],
    route: Annotated[
        Path | None,
        typer.Option("--route", help="Places, as x y yaw lines in the map's frame.", exists=True),
    ] = None,
    spacing: Annotated[
        float,
        typer.Option(help="Without --route: metres between places sampled in free space.", min=0.5),
    ] = 5.0,
    preset: PresetOption = "cpu",
    config: ConfigOption = None,
    overrides: SetOption = None,
    progress: ProgressOption = True,
) -> None:
    """Build the lidar scan context of every place straight from the map: the map's cells
    that a lidar driving the route would have seen (the first occupied cell along each ray
    from viewpoints along it), binned into the polar grid at each place. No simulator runs.

    Without --route, places are sampled every --spacing metres in the map's free space, near
    mapped structure. The file records the map (a database is refused beside another map) and
    the representation; `localize --database` takes it.

    [bold]Examples[/]:

        radar2lidar database --map maps/oxford/map.yaml --route poses_seq01.txt --out seq01.npz
        radar2lidar database --map slam_map.pcd --out town.npz --spacing 4
        radar2lidar localize drive/ --database seq01.npz --out loc
    """
    from radar2lidar.pipelines.map_database import build_map_database

    if out.suffix != ".npz":
        raise typer.BadParameter(f"{out}: the database is an .npz file", param_hint="--out")
    cfg = build_config(preset, config, overrides).representation
    db = build_map_database(
        map_path, out, cfg, route=route, spacing_m=spacing, progress=progress, log=console.print
    )
    console.print(f"[green]wrote[/] {out}: {len(db)} places")


def register(app: typer.Typer) -> None:
    app.command("database", help=reflow(database_command.__doc__))(database_command)
