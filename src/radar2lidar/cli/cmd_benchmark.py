"""radar2lidar benchmark: the paper's protocol, any map, real radar in a real lidar map, and
retrieval at a million places."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from radar2lidar.cli.common import (
    CheckpointOption,
    ConfigOption,
    DiscoLidarOption,
    DiscoRadarOption,
    PresetOption,
    SetOption,
    StrideOption,
    build_config,
    check_choice,
    command_group,
    console,
    fields,
    friendly_errors,
    parse_counts,
    print_results,
    reflow,
    training_runs,
)
from radar2lidar.vocabulary import Render

OutOption = Annotated[Path, typer.Option("--out", help="Output directory.")]
MaxKmOption = Annotated[
    float | None,
    typer.Option("--max-km", help="Drive only the first KM of each trajectory (all: omit)."),
]
OXFORD_SEQ01 = Path("../shared/real/maps/oxford/poses_seq01.txt")


def _default_train_routes(route: Path) -> list[Path]:
    """Oxford seq07 beside the default route (seq01); no second drive for a route of one's own."""
    return [route.with_name("poses_seq07.txt")] if route == OXFORD_SEQ01 else []


@friendly_errors
def paper_command(
    oxford: Annotated[
        Path,
        typer.Option(
            "--oxford", help="Folder holding the Oxford Radar RobotCar sequences (as unpacked)."
        ),
    ],
    mulran: Annotated[
        Path, typer.Option("--mulran", help="Folder holding the MulRan sequences (as unpacked).")
    ],
    out: OutOption = Path("paper_real"),
    sessions: Annotated[
        Path | None,
        typer.Option(
            "--sessions",
            help="YAML naming other sessions: {place: {database: NAME, query: NAME}} for the "
            "places oxford, riverside, kaist (default: the paper's Table 2).",
            exists=True,
            dir_okay=False,
        ),
    ] = None,
    max_km: Annotated[
        float | None,
        typer.Option(
            "--max-km",
            help="A quick run: each database drive's first KM and its query's pass along them.",
            min=0.1,
        ),
    ] = None,
    sweeps: Annotated[
        bool, typer.Option("--sweeps", help="Add the distance and margin sweeps (Fig. 4).")
    ] = False,
    preset: PresetOption = "paper",
    config: ConfigOption = None,
    overrides: SetOption = None,
) -> None:
    """The paper's experiments on the real datasets (Tables 3 and 4, Figs. 5 and 6). Sessions
    are the paper's Table 2: Oxford 10/01/2019 (training and database) and 11/01/2019 (query);
    MulRan Riverside02 (database) and Riverside01 (query); KAIST02 and KAIST01. Oxford is split
    by geography as the authors split it: the stretch 81-91 % along the route is evaluated,
    the rest (farther than 30 m from it) trains, so no evaluated place was trained on.

    Methods: Scan Context (the paper's 1 % ring-key candidates, and exhaustive), DiSCO and Joint
    trained on Oxford's training part with --preset, the shipped sim2real model (no training),
    and Joint + re-rank for both Joint models. Riverside and KAIST are searched with the Oxford
    models (generalisation); KAIST's query also closes loops on itself (Fig. 5).

    Every sequence is checked before any work, and one error lists whatever is missing. Writes
    OUT/results.md, OUT/metrics.json and each place's evaluation and PR curves under
    OUT/<place>/; a re-run reuses prepared sessions and trained runs. Without the datasets,
    `simulate --paper-datasets` writes small stand-ins under the same names, and `benchmark
    paper-sim` runs the protocol with simulated sensors in the real maps.

    [bold]Example[/]:

        radar2lidar benchmark paper --oxford /data/oxford --mulran /data/mulran --out paper_real

        radar2lidar benchmark paper --oxford /data/oxford --mulran /data/mulran --max-km 2
    """
    from radar2lidar.datasets.paper_sessions import load_sessions
    from radar2lidar.pipelines.paper_benchmark import run_paper_benchmark
    from radar2lidar.pipelines.paper_report import rich_paper_tables

    cfg = build_config(preset, config, overrides or [])
    summary = run_paper_benchmark(
        {"oxford": oxford, "mulran": mulran},
        out,
        cfg,
        sessions=load_sessions(sessions),
        max_km=max_km,
        sweeps=sweeps,
        log=console.print,
    )
    for table in rich_paper_tables(summary):
        console.print(table)
    console.print(f"wrote {out / 'results.md'} and {out / 'metrics.json'}")


@friendly_errors
def paper_sim_command(
    maps: Annotated[
        Path, typer.Option("--maps", help="Folder with oxford/ and kaist/ maps.", exists=True)
    ] = Path("../shared/real/maps"),
    out: OutOption = Path("paper_bench"),
    max_km: MaxKmOption = None,
    stride: StrideOption = 2,
    train_fraction: Annotated[
        float, typer.Option(help="Share of seq01 (from its start) used for training.")
    ] = 0.5,
    preset: PresetOption = "cpu",
    config: ConfigOption = None,
    overrides: SetOption = None,
) -> None:
    """The paper's protocol without the datasets, with simulated sensors: re-drive real Oxford
    seq01 and seq07 in the real Oxford lidar map with simulated radar
    and lidar; train on the first part of seq01; evaluate the rest of seq01 (database) against
    the same stretch of seq07 (query); then KAIST 02 (database) against KAIST 01 (query) with
    the same models, as the paper's generalisation test. Prints the Table 3 / Table 4 layout.
    Whole drives by default (13 min on 2 cores); --max-km 1.5 takes 7 min.

    [bold]Example[/]:

        radar2lidar benchmark paper-sim --maps ../shared/real/maps --out paper_bench --preset cpu
    """
    from radar2lidar.pipelines.paper_protocol import run_paper_protocol

    cfg = build_config(preset, config, [*fields("simulation", stride=stride), *(overrides or [])])
    res = run_paper_protocol(
        maps, out, cfg, max_km=max_km, train_fraction=train_fraction, log=console.print
    )
    print_results(
        res["oxford"], f"Table 3: Oxford seq01 (database) vs seq07 (query), preset {preset}"
    )
    print_results(
        res["kaist"], f"Table 4: KAIST 02 (database) vs 01 (query), not retrained, {preset}"
    )


@friendly_errors
def map_command(
    map_yaml: Annotated[
        Path,
        typer.Option(
            "--map",
            help="map.yaml of the world, or a point-cloud map (.pcd, .ply, .las, .laz).",
            exists=True,
        ),
    ],
    database: Annotated[Path, typer.Option("--database", help="Pose file of the map drive.")],
    query: Annotated[Path, typer.Option("--query", help="Pose file of the query drive.")],
    out: OutOption = Path("map_bench"),
    checkpoint: CheckpointOption = None,
    max_km: MaxKmOption = None,
    stride: StrideOption = 2,
    preset: PresetOption = "cpu",
    config: ConfigOption = None,
    overrides: SetOption = None,
) -> None:
    """Any map and pair of drives: simulate both, prepare, evaluate every method. Without
    --checkpoint it first trains all methods on the database drive, and says so.

    [bold]Example[/]:

        radar2lidar benchmark map --map kaist/map.yaml --database kaist/poses_kaist02.txt
        --query kaist/poses_kaist01.txt --checkpoint runs/joint
    """
    from radar2lidar.pipelines.map_benchmark import run_map_benchmark

    cfg = build_config(preset, config, [*fields("simulation", stride=stride), *(overrides or [])])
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
    print_results(metrics, title)


@friendly_errors
def real_command(
    queries: Annotated[
        Path,
        typer.Option(
            "--queries", help="Real radar drive (Oxford layout) to localise.", exists=True
        ),
    ] = Path("../shared/real/oxford-radar-partial"),
    map_yaml: Annotated[
        Path,
        typer.Option(
            "--map",
            help="map.yaml of the lidar map, or a point cloud (.pcd, .ply, .las, .laz).",
            exists=True,
        ),
    ] = Path("../shared/real/maps/oxford/map.yaml"),
    route: Annotated[
        Path,
        typer.Option(
            "--route", help="Poses of a drive through the map: the database.", exists=True
        ),
    ] = OXFORD_SEQ01,
    gps: Annotated[
        Path | None,
        typer.Option("--gps", help="The query drive's UTM track (default: QUERIES/gps/gps.csv)."),
    ] = None,
    route_frames: Annotated[
        int, typer.Option("--route-frames", help="Database: the route's first N poses.", min=2)
    ] = 1500,
    train_routes: Annotated[
        list[Path] | None,
        typer.Option(
            "--train-route",
            help="Another drive of the route (poses), simulated for training (repeatable).",
            exists=True,
        ),
    ] = None,
    out: OutOption = Path("real_bench"),
    checkpoint: CheckpointOption = None,
    train_joint: Annotated[
        bool,
        typer.Option(
            "--train-joint",
            help="Train Joint on the simulated drives, as DiSCO is, instead of using the "
            "shipped pretrained model.",
        ),
    ] = False,
    disco_radar: DiscoRadarOption = None,
    disco_lidar: DiscoLidarOption = None,
    distractors: Annotated[
        str | None,
        typer.Option(
            "--distractors",
            help="Wrong places to add to the database, comma-separated counts "
            "(e.g. 0,1000,10000): the scale study.",
        ),
    ] = None,
    distractor_sources: Annotated[
        list[str] | None,
        typer.Option(
            "--distractor-source",
            help="Where wrong places come from: town:SEED, or a route's pose file with its "
            "map.yaml beside it (repeatable; default: towns 7001-7005 and the KAIST routes "
            "beside the map's folder).",
        ),
    ] = None,
    distractor_cache: Annotated[
        Path | None,
        typer.Option(
            help="Folder the wrong places are built into once (default: OUT/distractors)."
        ),
    ] = None,
    distractor_render: Annotated[
        Render,
        typer.Option(
            help="How the scale study's places are built: simulated and prepared like the "
            "database, or every place (the true ones too) as the map's scan context at its "
            "pose, from its world's geometry: the render `radar2lidar database` gives, a few "
            "ms a place, for 100,000."
        ),
    ] = "simulated",
    simulated_queries: Annotated[
        int, typer.Option(help="Simulated radar queries of the scale study (evenly spaced).", min=1)
    ] = 200,
    stride: StrideOption = 2,
    preset: PresetOption = "cpu",
    config: ConfigOption = None,
    overrides: SetOption = None,
) -> None:
    """Real radar scans against a real lidar map: each scan is placed in the map by fitting its
    drive's GPS track to the route, then retrieved (R2L) among lidar scan contexts rendered from
    the map along the route's first --route-frames poses (every --stride-th).

    Methods: Scan Context both ways (the paper's 1 % ring-key candidates, and exhaustive), DiSCO
    and Joint. Joint is --checkpoint, else the shipped pretrained model (simulated towns only).
    DiSCO runs not given, and Joint with --train-joint, are trained on simulated drives: the
    database drive and each --train-route (default with the default route: Oxford seq07) cut
    to the same stretch. Nothing real is trained on.

    Prints recall@1 at 3, 5 and 10 m (10 m is the headline: the GPS fit's along-track error is
    metres), recall@1 % and the median rank of the true place; writes OUT/real_radar.json and
    one figure of queries and matches per method. Re-runs reuse the database and the models.

    --distractors adds wrong places (lidar of other worlds, never near a scan) to the database
    and reports every method at each count, for the real scans and for simulated radar of the
    --train-route, with the true place's median and worst rank, the share in the first 100,
    ms per query and memory (OUT/scale.json, a figure of recall against the count).

    [bold]Example[/]:

        radar2lidar benchmark real --out real_bench

        radar2lidar benchmark real --out real_bench --distractors 0,1000,10000

        radar2lidar benchmark real --out real_bench --distractors 0,100000 \\
            --distractor-render geometry
    """
    from radar2lidar.inference.pretrained import joint_run
    from radar2lidar.pipelines.distractors import default_sources, parse_source
    from radar2lidar.pipelines.real_radar import query_table, run_real_benchmark, table_title
    from radar2lidar.pipelines.real_radar_scale import QUERY_SETS, scale_table
    from radar2lidar.pipelines.report import rich_table

    counts = parse_counts(distractors, "--distractors")
    maps = map_yaml.resolve().parent.parent
    sources = (
        [parse_source(s, maps) for s in distractor_sources]
        if distractor_sources
        else default_sources(maps)
    )
    cfg = build_config(preset, config, [*fields("simulation", stride=stride), *(overrides or [])])
    res = run_real_benchmark(
        queries,
        map_yaml,
        route,
        out,
        cfg,
        gps=gps,
        route_frames=route_frames,
        train_routes=_default_train_routes(route) if train_routes is None else train_routes,
        runs=training_runs(
            checkpoint if train_joint else joint_run(checkpoint, log=console.print),
            disco_radar,
            disco_lidar,
        ),
        distractors=counts,
        distractor_sources=sources if counts else (),
        distractor_cache=distractor_cache,
        distractor_render=distractor_render,
        simulated_queries=simulated_queries,
        log=console.print,
    )
    fit = res["alignment"]
    console.print(
        f"GPS track fitted to {route.name}: median residual {fit['median_residual_m']:.2f} m, "
        f"{100 * fit['inlier_share']:.0f} % of fixes on the route"
    )
    console.print(rich_table(table_title(res), *query_table(res)))
    if res["trained"]["methods"]:
        console.print(
            f"{', '.join(res['trained']['methods'])} trained on simulated drives (no real data): "
            + ", ".join(Path(p).name for p in res["trained"]["on"])
        )
    for queries, label in QUERY_SETS.items():
        if queries in res.get("scale", {}):
            title = f"{label} against the database grown by wrong places, R2L"
            console.print(rich_table(title, *scale_table(res["scale"], queries)))
    console.print(f"wrote {out / 'real_radar.json'} and {', '.join(res['figures'])}")


def _int_option(flag: str, help: str):
    return Annotated[int | None, typer.Option(flag, help=help + " (default: from the size)", min=1)]


@friendly_errors
def retrieval_command(
    places: Annotated[int, typer.Option("--places", help="Database places to draw.", min=1)],
    out: OutOption = Path("retrieval_bench"),
    queries: Annotated[int, typer.Option(help="Queries, searched exactly too.", min=1)] = 1000,
    single_queries: Annotated[
        int, typer.Option(help="Of those, searched one at a time for latency.", min=1)
    ] = 200,
    threads: Annotated[int, typer.Option(help="FAISS (OpenMP) threads.", min=1)] = 2,
    kind: Annotated[
        str | None, typer.Option(help="flat, ivfpq or hnsw (default: from the size).")
    ] = None,
    nlist: _int_option("--nlist", "IVF cells") = None,
    nprobe: _int_option("--nprobe", "IVF cells probed per query") = None,
    pca: _int_option("--pca", "principal axes kept before quantising") = None,
    pq_m: _int_option("--pq-m", "PQ bytes per place") = None,
    shortlist: _int_option("--shortlist", "candidates re-ranked exactly") = None,
    query_noise: Annotated[
        float | None,
        typer.Option(
            help="The query sensor's noise, relative to the place signal "
            "(default: simulation.signature_bank's).",
            min=0,
        ),
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of the synthetic bank.")] = 0,
) -> None:
    """Retrieval at map scale: draw a synthetic bank of --places signatures (1,024 values,
    neighbours along trajectories, queries seen by a noisier sensor), open its index as
    `inference.signature_index` chooses it for the size (built once, saved beside the bank),
    and report build time, memory, ms per query (batched and one at a time) and recall@1 (the
    first match within 3 m) against exact search. Writes OUT/retrieval_benchmark.json; a
    rerun reuses the bank and the index.

    [bold]Example[/]:

        radar2lidar benchmark retrieval --places 1000000 --out retrieval_bench
    """
    from typing import get_args

    from radar2lidar.evaluation.ann import AnnKind
    from radar2lidar.pipelines.report import rich_table
    from radar2lidar.pipelines.retrieval_benchmark import RESULT_FILE, run_retrieval_benchmark
    from radar2lidar.simulation.signature_bank import SyntheticBank

    if kind is not None:
        check_choice(kind, get_args(AnnKind), "--kind")
    noise = {} if query_noise is None else {"query_noise": query_noise}
    spec = SyntheticBank(places, seed=seed, **noise)
    res = run_retrieval_benchmark(
        out,
        spec,
        queries=queries,
        single_queries=single_queries,
        threads=threads,
        log=console.print,
        kind=kind,
        nlist=nlist,
        nprobe=nprobe,
        pca=pca,
        pq_m=pq_m,
        shortlist=shortlist,
    )
    rows = [
        ["index", res["factory"], "built" if res["index_built"] else "read from disk"],
        ["index open", f"{res['index_open_s']:.1f} s", f"{res['index_file_mb']:.0f} MB on disk"],
        ["ms / query, batched", f"{res['ms_per_query_batched']:.3f}", f"{threads} threads"],
        ["ms / query, one at a time", f"{res['ms_per_query_single']:.3f}", ""],
        ["CPU ms / query, batched", f"{res['cpu_ms_per_query_batched']:.3f}", "all threads"],
        ["CPU ms / query, one at a time", f"{res['cpu_ms_per_query_single']:.3f}", ""],
        ["exact, batched", f"{res['exact_ms_per_query_batched']:.3f}", "ms / query"],
        ["recall@1 exact", f"{100 * res['recall_at_1_exact']:.1f} %", ""],
        ["recall@1 index", f"{100 * res['recall_at_1_index']:.1f} %", ""],
        ["recall@1 loss", f"{res['recall_at_1_loss_points']:.1f} points", ""],
        ["peak RSS", f"{res['peak_rss_mb']:.0f} MB", f"bank {res['bank_file_mb']:.0f} MB"],
    ]
    console.print(rich_table(f"{places:,} places, {res['queries']} queries", ["", "", ""], rows))
    console.print(f"wrote {out / RESULT_FILE}")


def register(app: typer.Typer) -> None:
    benchmark = command_group(
        "The paper's protocol on the real datasets, or on real maps and drives with simulated "
        "sensors; real radar in a real map; retrieval at scale."
    )
    benchmark.command("paper", help=reflow(paper_command.__doc__))(paper_command)
    benchmark.command("paper-sim", help=reflow(paper_sim_command.__doc__))(paper_sim_command)
    benchmark.command("map", help=reflow(map_command.__doc__))(map_command)
    benchmark.command("real", help=reflow(real_command.__doc__))(real_command)
    benchmark.command("retrieval", help=reflow(retrieval_command.__doc__))(retrieval_command)
    app.add_typer(benchmark, name="benchmark")
