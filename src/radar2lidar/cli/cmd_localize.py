"""radar2lidar localize: radar scans to metric poses in a lidar map, from one scan or a
sequence."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from radar2lidar.cli.common import (
    ConfigOption,
    PresetOption,
    ProgressOption,
    SetOption,
    StrideOption,
    build_config,
    check_choice,
    console,
    fields,
    friendly_errors,
    reflow,
)


@friendly_errors
def localize_command(
    query: Annotated[
        Path, typer.Argument(help="Radar folder any reader opens (Oxford, MulRan, simulated).")
    ],
    out: Annotated[Path, typer.Option("--out", help="Output folder (also the database cache).")],
    map_yaml: Annotated[
        Path | None,
        typer.Option(
            "--map",
            help="Lidar map: map.yaml, or a point cloud (.pcd, .ply, .las, .laz).",
            exists=True,
        ),
    ] = None,
    route: Annotated[
        Path | None,
        typer.Option("--route", help="Poses the map is queried at (x y yaw lines).", exists=True),
    ] = None,
    route_frames: Annotated[
        int | None, typer.Option(help="Use the route's first N poses only.", min=2)
    ] = None,
    stride: StrideOption = 2,
    database: Annotated[
        Path | None,
        typer.Option("--database", help="Prepared database drive (.npz).", exists=True),
    ] = None,
    checkpoint: Annotated[
        Path | None,
        typer.Option(
            "--checkpoint",
            help="Joint training run; default: the shipped pretrained model.",
            exists=True,
        ),
    ] = None,
    method: Annotated[str, typer.Option(help="joint or scan-context.")] = "joint",
    shortlist: Annotated[
        str,
        typer.Option(
            help="Joint's first stage: coarse (every place by the embeddings' low-pass "
            "correlation) or signature (the signature's nearest, searched as evaluation.* "
            "sets: backend, index, index_probes)."
        ),
    ] = "coarse",
    candidates: Annotated[
        int | None,
        typer.Option(
            help="Shortlisted places re-ranked by shift search (0: all; default: "
            "evaluation.exhaustive_candidates for coarse, the model's own rerank_candidates "
            "for signature, as `evaluate` re-ranks).",
            min=0,
        ),
    ] = None,
    sequence: Annotated[int, typer.Option(help="Scans fused by the sequence filter.", min=1)] = 1,
    refine: Annotated[
        bool, typer.Option(help="Register radar detections to the map (needs a map).")
    ] = True,
    detector: Annotated[str, typer.Option(help="k-strongest or cfar.")] = "k-strongest",
    accept: Annotated[
        float | None,
        typer.Option(
            help="Reject poses whose place distinctiveness is below this (default: 0.15 for "
            "joint, chosen for the shipped model with evaluation.rerank_scan_context_weight at "
            "its default; 0.08 for scan-context)."
        ),
    ] = None,
    correct_m: Annotated[float, typer.Option(help="A pose this close is correct.", min=0)] = 3.0,
    gps: Annotated[
        Path | None,
        typer.Option(
            "--gps",
            help="The query drive's GPS (gps.csv): truth by fitting it to the "
            "route, as `benchmark real` does.",
            exists=True,
        ),
    ] = None,
    figure_scan: Annotated[int | None, typer.Option(help="Scan drawn onto the map.")] = None,
    rerun: Annotated[
        Path | None,
        typer.Option(
            "--rerun",
            help="Also write the run as a Rerun recording (.rrd): map, route, each scan's "
            "estimate, detections and images on a timeline (pip install 'radar2lidar[viewer]').",
        ),
    ] = None,
    preset: PresetOption = "cpu",
    config: ConfigOption = None,
    overrides: SetOption = None,
    progress: ProgressOption = True,
) -> None:
    """Where was each radar scan in the lidar map, and facing which way?

    The database is a map with a route through it (lidar scan contexts rendered along the
    route once, cached under OUT) or a prepared drive (its map accumulated from its own lidar
    unless --map is given). Stages: place (a shortlist re-ranked by embedding shift search, or
    exhaustive Scan Context), yaw (the best shift, below a sector), --sequence N
    (a Bayes filter over places along the scans' motion), metric refinement (radar
    detections registered to the map) and acceptance by score.

    Writes OUT/poses.csv (timestamp, x, y, yaw, score, database index, accepted),
    OUT/poses.tum (evo reads it; truth.tum beside it when the queries have poses or --gps),
    OUT/summary.json (each stage's errors and recall at 3, 5 and 10 m) and figures.

    [bold]Examples[/]:

        radar2lidar localize drive/ --map maps/oxford/map.yaml --route poses_seq01.txt --out loc
        radar2lidar localize sim/session_01 --database prep/session_00.npz --sequence 5 --out loc
        radar2lidar localize sim/session_01 --database prep/session_00.npz --out loc --rerun loc.rrd
    """
    from radar2lidar.pipelines.localize import (
        LOCALIZE_METHODS,
        SHORTLISTS,
        LocalizeOptions,
        run_localization,
    )
    from radar2lidar.pipelines.stages import make_logger

    check_choice(method, LOCALIZE_METHODS, "--method")
    check_choice(shortlist, SHORTLISTS, "--shortlist")
    check_choice(detector, ("k-strongest", "cfar"), "--detector")
    if (database is None) == (route is None):
        raise typer.BadParameter("give --database, or --map with --route", param_hint="--database")
    if route is not None and map_yaml is None:
        raise typer.BadParameter("--route needs --map", param_hint="--map")
    cfg = build_config(preset, config, [*fields("simulation", stride=stride), *(overrides or [])])
    opts = LocalizeOptions(
        method=method,  # type: ignore[arg-type]
        shortlist=shortlist,  # type: ignore[arg-type]
        candidates=candidates,
        refine=refine,
        detector=detector,  # type: ignore[arg-type]
        sequence=sequence,
        accept=accept,
        correct_m=correct_m,
        figure_scan=figure_scan,
    )
    summary = run_localization(
        query, out, cfg, opts,
        map_yaml=map_yaml, route=route, database=database, route_frames=route_frames,
        checkpoint=checkpoint, gps=gps, rerun=rerun, progress=progress,
        log=make_logger(progress),
    )  # fmt: skip
    _print_summary(summary, out)


def _print_summary(summary: dict, out: Path) -> None:
    """Each stage's recall and its errors on correct places, as the summary holds them."""
    from rich.table import Table

    scored = [st for st in summary["stages"] if "recall" in st]
    distances = list(scored[0]["recall"]) if scored else []
    table = Table(title=f"{summary['scans']} scans, {summary['accepted']} accepted")
    for col in ("stage", *(f"R@{d} m" for d in distances), "pos. err. median", "yaw err. median"):
        table.add_column(col)
    for st in summary["stages"]:
        if "recall" not in st:
            table.add_row(st["stage"], *["-"] * (len(distances) + 2))
            continue
        pos = st["correct"]["position_error_m"]["median"]
        yaw = st["correct"]["yaw_error_deg"]["median"]
        table.add_row(
            st["stage"],
            *(f"{100 * st['recall'][d]:.1f}" for d in distances),
            "-" if pos is None else f"{pos:.2f} m",
            "-" if yaw is None else f"{yaw:.2f}°",
        )
    console.print(table)
    console.print(f"[green]wrote[/] {out}/poses.csv, poses.tum, summary.json")


def register(app: typer.Typer) -> None:
    app.command("localize", help=reflow(localize_command.__doc__))(localize_command)
