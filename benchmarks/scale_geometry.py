"""Recall among 100,000 distinct places (issue 22): the real scans and simulated radar of the
seq07 stretch against `benchmark real`'s 750 places grown by wrong places, every place built
straight from its world's geometry (`pipelines/geometry_places.py`).

The true places are the Oxford map's scan contexts at the database's poses (the images
`radar2lidar database` builds); the wrong places are the same render of procedural towns of
seeds no model or measurement had used (8001 on, of every town kind) and of the KAIST routes.
So the database holds one render throughout, and its figures stand beside those of the same
750 places built from the map with no wrong places, not beside the simulated database's.

    python benchmarks/scale_geometry.py --bench real_bench --cache geometry_places \\
        --distractors 0,1000,10000,100000 --out scale_geometry.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from radar2lidar.allocator import keep_freed_memory
from radar2lidar.config import load_config
from radar2lidar.inference.pretrained import joint_run
from radar2lidar.io_utils import write_json_atomic
from radar2lidar.pipelines.distractors import (
    DEFAULT_ROUTES,
    DistractorSource,
    check_capacity,
    distractor_pool,
)
from radar2lidar.pipelines.geometry_places import places_from_map
from radar2lidar.pipelines.map_drives import in_map_frame
from radar2lidar.pipelines.real_radar import HEADLINE_M, REPORTED_M
from radar2lidar.pipelines.real_radar_scale import evenly_spaced, run_scale_study, scale_report
from radar2lidar.pipelines.stages import StageTimer
from radar2lidar.preprocessing.store import PreparedSequence, load_prepared
from radar2lidar.vocabulary import SCAN_CONTEXT_METHODS

TOWN_SEED = 8001  # the study's first town: seeds from here on no model or measurement had used


def study_places(
    bench: Path, map_yaml: Path, maps: Path, cache: Path, towns: int, count: int
) -> tuple[PreparedSequence, PreparedSequence, PreparedSequence, list[str], dict[str, float]]:
    """(the map-built true places, the re-drive's simulated radar in the map's frame, the pool
    of at least `count` wrong places, the pool's sources, its build seconds per source)."""
    cfg = load_config("cpu", None, ["simulation.stride=2", "simulation.town_kind=mixed"])
    routes = [maps / r for r in DEFAULT_ROUTES if (maps / r).is_file()]
    sources = [DistractorSource(seed=TOWN_SEED + k) for k in range(towns)]
    sources += [DistractorSource(route=r) for r in routes]
    check_capacity(sources, count, cfg)
    timer = StageTimer(len(sources), lambda _: None)
    pool = distractor_pool(sources, cache, cfg, timer, False, render="geometry")
    print(f"{len(pool)} wrong places built in {sum(timer.timings.values()):.1f} s")
    database = places_from_map(
        load_prepared(bench / "prepared" / "session_00_map_frame.npz"), map_yaml
    )
    # the re-drive's simulated radar in the map's frame (in_map_frame writes it beside session_01)
    simulated = load_prepared(
        in_map_frame(bench / "prepared" / "session_01.npz", bench / "simulation")
    )
    labels = [f"towns {TOWN_SEED}-{TOWN_SEED + towns - 1}", *(r.stem for r in routes)]
    return database, simulated, pool, labels, timer.timings


def add_study_arguments(ap: argparse.ArgumentParser) -> None:
    """The arguments `study_places` takes, for the scripts that build its database."""
    ap.add_argument("--bench", type=Path, required=True, help="a `benchmark real` folder")
    ap.add_argument("--map", type=Path, default=Path("../shared/real/maps/oxford/map.yaml"))
    ap.add_argument("--maps", type=Path, default=Path("../shared/real/maps"))
    ap.add_argument("--cache", type=Path, required=True, help="the map-built wrong places")
    ap.add_argument("--towns", type=int, default=80, help=f"towns of seeds {TOWN_SEED}, ...")


def main() -> None:
    keep_freed_memory()  # as the CLI does: its per-query times are the CLI's
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_study_arguments(ap)
    ap.add_argument("--distractors", default="0,1000,10000,100000")
    ap.add_argument("--simulated-queries", type=int, default=100)
    ap.add_argument(
        "--rendered",
        action="append",
        default=[],
        metavar="NAME=BENCH",
        help="one more query set, NAME: the re-drive of another `benchmark real` folder, "
        "rendered with other simulation settings (e.g. stress=RB_stress, made with --set "
        "simulation.radar_model=stress)",
    )
    ap.add_argument("--checkpoint", type=Path, default=None, help="default: the shipped model")
    ap.add_argument("--out", type=Path, default=None, help="write the study as JSON here")
    ap.add_argument(
        "--models-only", action="store_true", help="leave Scan Context out (no model in it)"
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an evaluation override, e.g. evaluation.rerank_scan_context_weight=0.5",
    )
    args = ap.parse_args()
    counts = [int(n) for n in args.distractors.split(",")]
    database, simulated, pool, labels, build_s = study_places(
        args.bench, args.map, args.maps, args.cache, args.towns, max(counts)
    )
    evaluation = load_config("cpu", None, args.set).evaluation
    queries = {
        "real": load_prepared(args.bench / "real_queries.npz"),
        "simulated": evenly_spaced(simulated, args.simulated_queries),
    }
    for rendered in args.rendered:
        name, _, bench = rendered.partition("=")
        if not bench or name in queries:
            ap.error(f"--rendered {rendered!r}: give NAME=BENCH, a NAME other than {list(queries)}")
        path = in_map_frame(Path(bench) / "prepared" / "session_01.npz", Path(bench) / "simulation")
        queries[name] = evenly_spaced(load_prepared(path), args.simulated_queries)
    scale = run_scale_study(
        database,
        queries,
        pool,
        counts,
        {"joint": joint_run(args.checkpoint)},
        evaluation,
        distances=REPORTED_M,
        rank_distance={
            name: HEADLINE_M if name == "real" else evaluation.distance_threshold
            for name in queries
        },
        skip=SCAN_CONTEXT_METHODS if args.models_only else (),
        log=print,
    )
    scale["sources"] = labels
    scale["build_s"] = build_s
    scale["evaluation"] = evaluation.model_dump(mode="json")
    print("\n".join(scale_report(scale)))
    if args.out is not None:
        write_json_atomic(args.out, scale)


if __name__ == "__main__":
    main()
