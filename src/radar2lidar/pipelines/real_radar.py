"""The real-radar benchmark: real Navtech scans, placed in a real lidar map by their drive's GPS
track, retrieved against lidar scan contexts rendered from that map along a reference route.

Ground truth: the drive's GPS track is fitted rigidly onto the reference route (alignment.py);
each scan's pose is the fitted track's at mid-sweep (the file name is the first azimuth's time).
The along-track error of such a fit is metres on straight roads, so recall is read at 10 m, with
3 and 5 m beside it. The database is the reference route's first frames re-driven in the map with
simulated sensors and prepared like every other benchmark's, so re-runs reuse it. Nothing real
enters training: models not given are trained on simulated drives of the database stretch (the
CLI gives Joint as the shipped pretrained model, trained on simulated towns, unless told to
train it too).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from radar2lidar.alignment import TrackAlignment, poses_along_track
from radar2lidar.config import (
    EvaluationConfig,
    Radar2LidarConfig,
    RepresentationConfig,
    SimulationConfig,
)
from radar2lidar.datasets.base import RadarScan
from radar2lidar.datasets.base import Sequence as Recording
from radar2lidar.datasets.conventions import NAVTECH_SWEEP_US
from radar2lidar.datasets.gps import fit_track, read_utm_track
from radar2lidar.datasets.occupancy_map import load_pose_file
from radar2lidar.datasets.oxford import OxfordSequence
from radar2lidar.errors import DatasetError
from radar2lidar.evaluation.scoring import task_metrics
from radar2lidar.evaluation.transfer import bank_transfer
from radar2lidar.geometry import transform_points
from radar2lidar.io_utils import locks_output, write_json_atomic, write_text_atomic
from radar2lidar.pipelines.descriptors import DescriptorBank, load_embedders, load_sessions
from radar2lidar.pipelines.distractors import DistractorSource, check_capacity, distractor_pool
from radar2lidar.pipelines.evaluate import run_tasks
from radar2lidar.pipelines.geometry_places import places_from_map
from radar2lidar.pipelines.map_drives import drive_pair, in_map_frame, route_prefix
from radar2lidar.pipelines.real_radar_scale import evenly_spaced, run_scale_study, scale_report
from radar2lidar.pipelines.report import markdown_table
from radar2lidar.pipelines.stages import StageTimer, make_logger, train_methods
from radar2lidar.preprocessing.polar_images import quantise, radar_scan_context
from radar2lidar.preprocessing.store import PreparedSequence, load_prepared, save_prepared
from radar2lidar.vocabulary import METHODS, TRAINING_METHODS, Render

HEADLINE_M = 10.0
REPORTED_M = (3.0, 5.0, 10.0)


def gps_truth(seq: Recording, gps: Path, route_xy: np.ndarray) -> tuple[np.ndarray, TrackAlignment]:
    """Each radar scan's pose in the route's frame, from the drive's GPS track fitted onto the
    route, at mid-sweep (a scan's timestamp is its first azimuth's)."""
    track_t, track_xy = read_utm_track(gps)
    fit = fit_track(gps, track_xy, route_xy)
    mid_sweep = seq.timestamps + NAVTECH_SWEEP_US // 2
    try:
        poses = poses_along_track(mid_sweep, track_t, transform_points(fit.transform, track_xy))
    except ValueError as e:
        raise DatasetError(gps, f"does not cover the radar scans of {seq.root}: {e}") from e
    return poses, fit


def real_queries(
    queries_dir: Path, gps: Path, route_xy: np.ndarray, cfg: RepresentationConfig
) -> tuple[PreparedSequence, TrackAlignment]:
    """The drive's radar scan contexts with their ground-truth poses in the route's frame."""
    seq = OxfordSequence(queries_dir, lidar="none")
    poses, fit = gps_truth(seq, gps, route_xy)
    radar_sc = np.stack([quantise(radar_scan_context(seq.radar(i), cfg)) for i in range(len(seq))])
    prepared = PreparedSequence(
        name=f"{seq.name}_real_radar",
        source=str(queries_dir),
        timestamps=np.asarray(seq.timestamps, np.int64),
        poses=poses,
        radar_sc=radar_sc,
        lidar_sc=np.zeros_like(radar_sc),  # radar only: only R2L is asked of these queries
        config=cfg,
    )
    return prepared, fit


def table_title(result: Mapping[str, Any]) -> str:
    q, db = result["queries"], result["database"]
    return (
        f"{q['scans']} real radar scans vs {db['frames']} lidar frames along "
        f"{Path(db['route']).name}, R2L"
    )


def query_table(metrics: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    """(columns, rows) of the benchmark's table: one row per method."""
    cols = ["Method", *(f"R@1 {d:g} m" for d in REPORTED_M), "R@1%", "median rank"]
    rows = []
    for name, m in metrics["methods"].items():
        by_d = m["recall@1_by_distance"]
        rank = m.get("median_true_rank")
        rows.append(
            [
                name,
                *(f"{100 * by_d[f'{d:g}']:.0f}" for d in REPORTED_M),
                f"{100 * m['recall@1%']:.0f}",
                f">{m['ranking_length']}" if rank is None else f"{rank:g}",
            ]
        )
    return cols, rows


def score_queries(
    db_path: Path,
    q_path: Path,
    runs: Mapping[str, Path],
    cfg: EvaluationConfig,
    out: Path,
    progress: bool,
    twin_path: Path | None = None,
) -> dict[str, Any]:
    """R2L of every method for the real queries: metrics, top-1 per query and one figure each.
    The ranking is the whole database, so the true place's rank is exact. With the scans'
    twins (`twin_path`) and a Joint run, Joint's transfer measure too, from the same
    descriptors."""
    from radar2lidar.plotting.real_radar import plot_real_matches

    db, q = load_sessions(db_path, q_path)
    ev = cfg.model_copy(
        update={
            "tasks": ("R2L",),
            "distance_threshold": HEADLINE_M,
            "recall_distances": REPORTED_M,
            "max_n": len(db),
        }
    )
    embedders = load_embedders(runs, db.radar_sc.shape[1:])
    twins = {} if twin_path is None else {"twin": load_prepared(twin_path)}
    bank = DescriptorBank({"database": db, "query": q, **twins}, embedders, make_logger(progress))
    retrievals = {m: per["R2L"] for m, per in run_tasks(bank, ev).items()}
    transfer = (
        bank_transfer(bank, HEADLINE_M, real="query") if twins and "joint" in embedders else None
    )
    figures = [
        plot_real_matches(out / f"real_matches_{m}.png", METHODS[m], q, db, r.ranking[:, 0])
        for m, r in retrievals.items()
    ]
    return {
        "database_frames": len(db),
        "metrics": {
            METHODS[m]: task_metrics(r, q.poses, db.poses, ev) for m, r in retrievals.items()
        },
        "top1": {METHODS[m]: r.ranking[:, 0].tolist() for m, r in retrievals.items()},
        "figures": [f.name for f in figures],
        "transfer": transfer,
    }


@dataclass
class RealScene:
    """Real queries placed in the map, and the simulated drives rendered along the route."""

    queries: Path  # prepared real radar scans with their map-frame poses
    database: Path  # the simulated database drive, in the map frame
    drives_prepared: list[Path]  # every simulated drive (database first), for training
    drives: list[Path]  # their pose files
    fit: TrackAlignment
    gps: Path
    scans: int


def place_and_render(
    queries_dir: Path,
    map_yaml: Path,
    route: Path,
    out: Path,
    cfg: Radar2LidarConfig,
    timer: StageTimer,
    *,
    gps: Path | None = None,
    route_frames: int = 1500,
    train_routes: Sequence[Path] = (),
    progress: bool = True,
) -> RealScene:
    """Place the real scans in the map by their GPS track; simulate and prepare the route's
    first `route_frames` poses (the database) and each of `train_routes`. Re-runs reuse both."""
    queries_dir, map_yaml, route, out = Path(queries_dir), Path(map_yaml), Path(route), Path(out)
    gps = Path(gps) if gps is not None else queries_dir / "gps" / "gps.csv"
    out.mkdir(parents=True, exist_ok=True)
    cfg.save(out / "config.yaml")
    route_xy = load_pose_file(route)
    queries, fit = timer(
        "place the real scans", lambda: real_queries(queries_dir, gps, route_xy, cfg.representation)
    )
    q_path = out / "real_queries.npz"
    save_prepared(q_path, queries)
    prefix = route_prefix(route, route_frames, out / "route")
    drives = [prefix, *map(Path, train_routes)]
    prepared = drive_pair(cfg, map_yaml, drives, out, timer, max_km=None, progress=progress)
    db_path = in_map_frame(prepared[0], out / "simulation")
    return RealScene(q_path, db_path, prepared, drives, fit, gps, len(queries))


def compare_cross_modal(
    q_path: Path, db_path: Path, queries_dir: Path, map_yaml: Path, sim: SimulationConfig, out: Path
) -> dict[str, Any]:
    """The cross-modal realism measure of the real scans and of their simulated twins, against
    the same lidar database; writes its figure into `out`.

    A twin is the Oxford radar simulated at its real scan's own pose in the map's world, with the
    real scan's azimuths, once per radar model. Twins taken at database frames instead would sit
    exactly on their lidar image, while a real scan is metres from the nearest one: that alone
    made the simulated radar look 0.12-0.17 closer to the lidar than the real scans.
    The twins of the configured radar model are kept as OUT/twin_queries.npz.
    """
    from radar2lidar.datasets.occupancy_map import load_occupancy_map
    from radar2lidar.plotting.realism import cross_modal_figure
    from radar2lidar.simulation.jobs import world_of_map
    from radar2lidar.simulation.radar_model import (
        OXFORD_RADAR_MODEL,
        RADAR_CALIBRATIONS,
        calibrated,
    )
    from radar2lidar.simulation.realism import cross_modal_measure, sweeps_at_poses

    db, q = load_sessions(db_path, q_path)
    lidar, real_images = db.lidar_images(), q.radar_images()
    world = world_of_map(sim, load_occupancy_map(map_yaml))
    seq = OxfordSequence(queries_dir, lidar="none")
    scans = [seq.radar(i) for i in range(len(seq))]
    result: dict[str, Any] = {}
    twins = {}
    try:
        result["real"] = cross_modal_measure(real_images, q.poses, lidar, db.poses)
        for name in RADAR_CALIBRATIONS:
            model = replace(
                calibrated(OXFORD_RADAR_MODEL, name),
                sub_rays=sim.radar_sub_rays,
                echo_range=sim.radar_echo_range,
            )
            sweeps = sweeps_at_poses(world, q.poses, model, sim.seed)
            twins[name] = twin_images(scans, sweeps, q.config)
            result[name] = cross_modal_measure(twins[name], q.poses, lidar, db.poses)
    except ValueError as e:
        raise DatasetError(q_path, f"cannot be compared with {db_path.name}: {e}") from e
    twin = replace(
        q,
        name="twins",
        radar_sc=np.round(twins[sim.radar_model] * 255).astype(np.uint8),
        lidar_sc=np.zeros_like(q.lidar_sc),
    )
    save_prepared(out / "twin_queries.npz", twin)
    figure = cross_modal_figure(
        out / "cross_modal_realism.png",
        real_images,
        twins[sim.radar_model],
        lidar,
        result["real"],
        result[sim.radar_model],
        f"simulated radar, {sim.radar_model} model",
    )
    return {**result, "figure": figure.name}


def twin_images(
    scans: Sequence[RadarScan], sweeps: np.ndarray, cfg: RepresentationConfig
) -> np.ndarray:
    """Scan contexts [N, R, S] in [0, 1] of simulated sweeps (uint8 [N, azimuths, bins]) read
    with their real scans' azimuths and range bins, quantised as the real ones are stored."""
    images = []
    for scan, sweep in zip(scans, sweeps, strict=True):
        power = sweep[:, : scan.power.shape[1]].astype(np.float32) / 255.0
        images.append(quantise(radar_scan_context(replace(scan, power=power), cfg)) / 255.0)
    return np.stack(images)


@locks_output
def run_real_benchmark(
    queries_dir: Path,
    map_yaml: Path,
    route: Path,
    out: Path,
    cfg: Radar2LidarConfig,
    *,
    gps: Path | None = None,
    route_frames: int = 1500,
    train_routes: Sequence[Path] = (),
    runs: Mapping[str, Path | None] | None = None,
    distractors: Sequence[int] = (),
    distractor_sources: Sequence[DistractorSource] = (),
    distractor_cache: Path | None = None,
    distractor_render: Render = "simulated",
    simulated_queries: int = 200,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Real radar queries against the map's lidar along the route; returns and writes
    OUT/real_radar.json (alignment, per-method metrics, per-query top-1), OUT/results.md and
    figures.

    `runs` (keyed by training method) replaces the models trained by default; a method whose
    run is not given is trained (resumably, so re-runs reuse it) on the simulated database drive
    and on each of `train_routes` (other drives of the route, cut to the database stretch),
    which give training the revisits it needs.

    `distractors` (counts of wrong places, e.g. 0, 1000, 10000) adds the scale study: the
    database grown by that many places of `distractor_sources` (built once into
    `distractor_cache`, default OUT/distractors), queried by the real scans and by at most
    `simulated_queries` frames of the first training route's simulated radar; written as
    OUT/scale.json, a table in results.md and a figure. With `distractor_render="geometry"`
    every place of that study, the true ones too, is built from its world's geometry
    (`geometry_places`): the render `radar2lidar database` gives, and fast enough for 100,000.
    """
    given = {k: v for k, v in (runs or {}).items() if v is not None}
    missing = [m for m in TRAINING_METHODS if m not in given]
    if distractors:  # before any work: a request the sources cannot meet fails at once
        check_capacity(distractor_sources, max(distractors), cfg)
    # place, simulate, prepare, train, evaluate; then each source's two stages and the study
    per_source = 1 if distractor_render == "geometry" else 2
    stages = 4 + bool(missing) + (per_source * len(distractor_sources) + 1 if distractors else 0)
    timer = StageTimer(stages, log)
    scene = place_and_render(
        queries_dir, map_yaml, route, out, cfg, timer,
        gps=gps, route_frames=route_frames, train_routes=train_routes, progress=progress,
    )  # fmt: skip
    # side by side, one thread each: the command's 5-minute budget on 2 cores
    trained = train_methods(
        cfg,
        scene.drives_prepared,
        out / "runs",
        timer,
        methods=missing,
        progress=progress,
        parallel=True,
    )
    q_path, db_path = scene.queries, scene.database
    all_runs = {**trained, **given}

    # the twins it simulates (OUT/twin_queries.npz) are scored beside the real scans
    cross_modal = compare_cross_modal(q_path, db_path, queries_dir, map_yaml, cfg.simulation, out)
    twin_path = out / "twin_queries.npz"
    scored = timer(
        "evaluate",
        lambda: score_queries(db_path, q_path, all_runs, cfg.evaluation, out, progress, twin_path),
    )
    result = {
        "queries": {"path": str(queries_dir), "gps": str(scene.gps), "scans": scene.scans},
        "database": {
            "map": str(map_yaml),
            "route": str(route),
            "route_frames": route_frames,
            "frames": scored["database_frames"],
        },
        "alignment": scene.fit.summary(),
        "query_poses": load_prepared(q_path).poses.tolist(),
        "models": {k: str(v) for k, v in all_runs.items()},
        "trained": {"methods": missing, "on": [str(p) for p in scene.drives]},
        "cross_modal_realism": cross_modal,
        "transfer": scored["transfer"],
        "methods": scored["metrics"],
        "top1": scored["top1"],
        "figures": scored["figures"],
        "timings_s": timer.timings,
    }
    report = ["# " + table_title(result), "", *markdown_table(*query_table(result)), ""]
    if distractors:
        from radar2lidar.plotting.real_radar import plot_recall_against_places

        pool = distractor_pool(
            distractor_sources, distractor_cache or out / "distractors", cfg, timer, progress,
            render=distractor_render,
        )  # fmt: skip
        database = load_prepared(db_path)
        if distractor_render == "geometry":
            database = places_from_map(database, map_yaml)
        queries = {"real": load_prepared(q_path)}
        if len(scene.drives_prepared) > 1:
            simulated = in_map_frame(scene.drives_prepared[1], out / "simulation")
            queries["simulated"] = evenly_spaced(load_prepared(simulated), simulated_queries)
        scale = timer(
            "scale study",
            lambda: run_scale_study(
                database, queries, pool, distractors, all_runs, cfg.evaluation,
                distances=REPORTED_M,
                rank_distance={"real": HEADLINE_M, "simulated": cfg.evaluation.distance_threshold},
                twins=load_prepared(twin_path),
                log=make_logger(progress),
            ),
        )  # fmt: skip
        scale["sources"] = [s.label for s in distractor_sources]
        scale["render"] = distractor_render
        scale["figure"] = plot_recall_against_places(out / "recall_against_places.png", scale).name
        write_json_atomic(out / "scale.json", scale)
        result["scale"] = scale
        result["timings_s"] = timer.timings
        report += scale_report(scale)
    write_json_atomic(out / "real_radar.json", result)
    write_text_atomic(out / "results.md", "\n".join(report))
    return result
