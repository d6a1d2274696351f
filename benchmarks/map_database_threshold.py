"""How `map_scan_contexts.MIN_CELLS` was chosen: for each candidate, the images built straight
from the map beside the simulator's render of the same places (mean Scan Context distance, the
occupied share, the cells both hold). The rule: the candidate of smallest mean distance, on the
KAIST map (Oxford is where `bench_map_database.py` reports agreement and recall).

The render is a `benchmark real` distractor source (its cache holds the simulated, prepared
kaist01 route and the simulation's world.json, whose offset moves its poses to the map frame):

    python benchmarks/map_database_threshold.py --map ../shared/real/maps/kaist/map.yaml \
        --render real_bench/distractors/kaist_poses_kaist01
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import radar2lidar.preprocessing.map_scan_contexts as msc
from radar2lidar.baselines.scan_context import sc_distance_matrix
from radar2lidar.datasets.occupancy_map import load_occupancy_map
from radar2lidar.preprocessing.store import load_prepared


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", type=Path, required=True)
    ap.add_argument("--render", type=Path, required=True, help="a distractor source's folder")
    ap.add_argument("--every", type=int, default=3, help="compare every n-th place")
    args = ap.parse_args()
    sim = load_prepared(args.render / "prepared" / "session_00.npz")
    offset = json.loads((args.render / "simulation" / "world.json").read_text())
    poses = sim.poses - [*offset["reader_offset_xy"], 0.0]
    rows = np.arange(0, len(sim), args.every)
    occ = load_occupancy_map(args.map)
    rendered = sim.lidar_sc[rows].astype(bool)
    for cells in (1, 2, 3, 4):
        msc.MIN_CELLS = cells
        direct = np.stack(list(msc.map_scan_contexts(occ, poses, sim.config)))[rows].astype(bool)
        distance = np.mean(
            [
                sc_distance_matrix(
                    direct[i : i + 1].astype(np.uint8), rendered[i : i + 1].astype(np.uint8)
                )[0, 0]
                for i in range(len(rows))
            ]
        )
        both = (direct & rendered).sum()
        print(
            f"MIN_CELLS {cells}: mean SC distance {distance:.4f}, occupied {direct.mean():.3f} "
            f"(rendered {rendered.mean():.3f}), of direct in render {both / direct.sum():.3f}, "
            f"of render in direct {both / rendered.sum():.3f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
