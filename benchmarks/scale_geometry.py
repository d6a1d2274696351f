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
from radar2lidar.preprocessing.store import load_prepared
from radar2lidar.vocabulary import SCAN_CONTEXT_METHODS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bench", type=Path, required=True, help="a `benchmark real` folder")
    ap.add_argument("--map", type=Path, default=Path("../shared/real/maps/oxford/map.yaml"))
    ap.add_argument("--maps", type=Path, default=Path("../shared/real/maps"))
    ap.add_argument("--cache", type=Path, required=True, help="the wrong places' folder")
    ap.add_argument("--distractors", default="0,1000,10000,100000")
    ap.add_argument("--towns", type=int, default=80, help="towns of seeds 8001, 8002, ...")
    ap.add_argument("--simulated-queries", type=int, default=100)
    ap.add_argument("--checkpoint", type=Path, default=None, help="default: the shipped model")
    ap.add_argument("--out", type=Path, default=None, help="write the study as JSON here")
    ap.add_argument(
        "--models-only", action="store_true", help="leave Scan Context out (no model in it)"
    )
    args = ap.parse_args()
    cfg = load_config("cpu", None, ["simulation.stride=2", "simulation.town_kind=mixed"])
    counts = [int(n) for n in args.distractors.split(",")]
    routes = [args.maps / r for r in DEFAULT_ROUTES if (args.maps / r).is_file()]
    sources = [DistractorSource(seed=8001 + k) for k in range(args.towns)]
    sources += [DistractorSource(route=r) for r in routes]
    check_capacity(sources, max(counts), cfg)
    timer = StageTimer(len(sources), lambda _: None)
    pool = distractor_pool(sources, args.cache, cfg, timer, False, render="geometry")
    print(f"{len(pool)} wrong places built in {sum(timer.timings.values()):.1f} s")

    database = places_from_map(
        load_prepared(args.bench / "prepared" / "session_00_map_frame.npz"), args.map
    )
    # the re-drive's simulated radar in the map's frame (in_map_frame writes it beside session_01)
    simulated = load_prepared(
        in_map_frame(args.bench / "prepared" / "session_01.npz", args.bench / "simulation")
    )
    queries = {
        "real": load_prepared(args.bench / "real_queries.npz"),
        "simulated": evenly_spaced(simulated, args.simulated_queries),
    }
    scale = run_scale_study(
        database,
        queries,
        pool,
        counts,
        {"joint": joint_run(args.checkpoint)},
        cfg.evaluation,
        distances=REPORTED_M,
        rank_distance={"real": HEADLINE_M, "simulated": cfg.evaluation.distance_threshold},
        skip=SCAN_CONTEXT_METHODS if args.models_only else (),
        log=print,
    )
    scale["sources"] = [f"towns 8001-{8000 + args.towns}", *(r.stem for r in routes)]
    scale["build_s"] = timer.timings
    print("\n".join(scale_report(scale)))
    if args.out is not None:
        write_json_atomic(args.out, scale)


if __name__ == "__main__":
    main()
