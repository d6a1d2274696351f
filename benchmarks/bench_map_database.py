"""`radar2lidar database` against the simulator's render of the same places: speed, image
agreement, and real-scan recall (issue 23, part 1).

Speed: every pose of --route built straight from --map, and the simulator's database of the
route's first --simulated-poses poses (simulate and prepare, as `localize --map --route` builds
it), both in this run; the ratio is per place.

Agreement (with --bench, a `benchmark real` folder): at the places of its simulated database,
the images built from the map beside the rendered ones (the share of occupied cells they share,
and the mean Scan Context distance between the two at each place), and the real scans' recall@1
against each database for every method `benchmark real` scores, from the same code.

    python benchmarks/bench_map_database.py --map ../shared/real/maps/oxford/map.yaml \
        --route ../shared/real/maps/oxford/poses_seq01.txt --bench real_bench --out map_db
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from radar2lidar.baselines.scan_context import sc_distance_matrix
from radar2lidar.config import load_config
from radar2lidar.datasets.occupancy_map import load_pose_file
from radar2lidar.pipelines import localize_database as dbs
from radar2lidar.pipelines.geometry_places import places_from_map
from radar2lidar.pipelines.map_database import build_map_database
from radar2lidar.pipelines.stages import StageTimer
from radar2lidar.preprocessing.store import load_prepared


def speed(args, cfg) -> dict:
    n = len(load_pose_file(args.route))
    t = time.perf_counter()
    build_map_database(args.map, args.out / "direct.npz", cfg.representation, route=args.route,
                       progress=False, log=lambda _: None)  # fmt: skip
    direct_s = time.perf_counter() - t
    t = time.perf_counter()
    sim = dbs.from_map(args.map, args.route, args.out / "simulated", cfg,
                       StageTimer(2, lambda _: None), args.simulated_poses, False)  # fmt: skip
    simulated_s = time.perf_counter() - t
    k = len(sim.prepared)
    return {
        "places": n,
        "direct_s": direct_s,
        "simulated_places": k,
        "simulated_s": simulated_s,
        "per_place_ms": {"direct": 1e3 * direct_s / n, "simulated": 1e3 * simulated_s / k},
        "simulated_over_direct_per_place": (simulated_s / k) / (direct_s / n),
    }


def agreement(args, cfg) -> dict:
    from radar2lidar.pipelines.real_radar import score_queries

    bench = args.bench
    rendered_path = bench / "prepared" / "session_00_map_frame.npz"
    rendered = load_prepared(rendered_path)
    direct_db = places_from_map(rendered, args.map)
    direct = direct_db.lidar_sc
    both = (direct.astype(bool) & rendered.lidar_sc.astype(bool)).sum()
    sc = [float(sc_distance_matrix(direct[i : i + 1], rendered.lidar_sc[i : i + 1])[0, 0])
          for i in range(len(direct))]  # fmt: skip
    direct_path = args.out / "direct_at_rendered_places.npz"
    from radar2lidar.preprocessing.store import save_prepared

    save_prepared(direct_path, direct_db)
    runs = json.loads((bench / "real_radar.json").read_text())["models"]
    runs = {k: Path(v) for k, v in runs.items()}
    recall = {}
    for name, path in (("simulated", rendered_path), ("direct", direct_path)):
        scored = score_queries(path, bench / "real_queries.npz", runs, cfg.evaluation,
                               args.out / name, progress=False)  # fmt: skip
        recall[name] = {m: v["recall@1_by_distance"] for m, v in scored["metrics"].items()}
    return {
        "places": len(direct),
        "occupied_share": {
            "direct": float(direct.mean()),
            "simulated": float(rendered.lidar_sc.astype(bool).mean()),
        },
        "shared_of_direct": float(both / max(direct.astype(bool).sum(), 1)),
        "shared_of_simulated": float(both / max(rendered.lidar_sc.astype(bool).sum(), 1)),
        "scan_context_distance_mean": float(np.mean(sc)),
        "real_recall_at_1": recall,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", type=Path, required=True)
    ap.add_argument("--route", type=Path, required=True)
    ap.add_argument("--simulated-poses", type=int, default=400)
    ap.add_argument("--bench", type=Path, default=None, help="a `benchmark real` folder")
    ap.add_argument("--out", type=Path, default=Path("map_db"))
    ap.add_argument("--skip-speed", action="store_true")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    cfg = load_config("cpu")
    result: dict = {"machine": {"cpus": os.cpu_count()}}
    if not args.skip_speed:
        result["speed"] = speed(args, cfg)
    if args.bench is not None:
        result["agreement"] = agreement(args, cfg)
    print(json.dumps(result, indent=2))
    (args.out / "result.json").write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
