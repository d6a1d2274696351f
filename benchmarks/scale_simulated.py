"""A simulated database and query drive (the demo's test split, say) against the database grown
by wrong places: the scale study of `benchmark real --distractors`, for simulated radar only.

The wrong places are `benchmark real`'s default sources, built into (or read from) `--cache`.
The Joint model is the shipped one unless `--checkpoint` names a run; DiSCO runs if given.

    python benchmarks/scale_simulated.py --database demo_out/splits/session_00_test.npz \\
        --query demo_out/splits/session_01_test.npz --cache real_bench/distractors \\
        --distractors 0,1000,10000
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from radar2lidar.config import load_config
from radar2lidar.inference.pretrained import joint_run
from radar2lidar.pipelines.distractors import check_capacity, default_sources, distractor_pool
from radar2lidar.pipelines.real_radar import REPORTED_M
from radar2lidar.pipelines.real_radar_scale import run_scale_study, scale_report
from radar2lidar.pipelines.stages import StageTimer
from radar2lidar.preprocessing.store import load_prepared


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--database", type=Path, required=True)
    ap.add_argument("--query", type=Path, required=True)
    ap.add_argument("--cache", type=Path, required=True, help="the wrong places' folder")
    ap.add_argument("--maps", type=Path, default=Path("../shared/real/maps"))
    ap.add_argument("--distractors", default="0,1000,10000")
    ap.add_argument("--checkpoint", type=Path, default=None, help="default: the shipped model")
    ap.add_argument("--out", type=Path, default=None, help="write the study as JSON here")
    args = ap.parse_args()
    cfg = load_config("cpu", None, ["simulation.stride=2"])
    counts = [int(n) for n in args.distractors.split(",")]
    sources = default_sources(args.maps)
    check_capacity(sources, max(counts), cfg)
    pool = distractor_pool(sources, args.cache, cfg, StageTimer(2 * len(sources), print), False)
    scale = run_scale_study(
        load_prepared(args.database),
        {"simulated": load_prepared(args.query)},
        pool,
        counts,
        {"joint": joint_run(args.checkpoint)},
        cfg.evaluation,
        distances=REPORTED_M,
        rank_distance={"simulated": cfg.evaluation.distance_threshold},
    )
    scale["sources"] = [s.label for s in sources]
    print("\n".join(scale_report(scale)))
    if args.out is not None:
        args.out.write_text(json.dumps(scale, indent=1))


if __name__ == "__main__":
    main()
