"""What separates the simulated radar from the real scans: the figures the radar calibration of
issue 12 was read from (docs/benchmarks.md, cross-modal realism).

Needs a finished `radar2lidar simulate --compare-real REAL --map MAP --poses ROUTE --out OUT`
folder (its prepared lidar database and placed real scans). For each radar model it simulates
the Oxford radar at the real scans' poses and prints:
1. the cross-modal measure with the radar twins at the real scans' poses, and at the database
   frames nearest to them (where each twin sits on its own lidar image, as the measure once
   did), to show how much a metre or two of offset moves it;
2. raw-sweep statistics, real against simulated: codes at 30-80 m, and the azimuths whose
   weakest far bins (20th percentile over 40-80 m) stand above the sweep's floor.

    python benchmarks/radar_realism_diagnostics.py OUT --real ../shared/real/oxford-radar-partial
        --map ../shared/real/maps/oxford/map.yaml
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from radar2lidar.config import load_config
from radar2lidar.datasets.factory import open_sequence
from radar2lidar.datasets.occupancy_map import load_occupancy_map
from radar2lidar.datasets.oxford import OxfordSequence
from radar2lidar.pipelines.descriptors import load_sessions
from radar2lidar.pipelines.real_radar import twin_images
from radar2lidar.simulation.jobs import world_of_map
from radar2lidar.simulation.radar_model import OXFORD_RADAR_MODEL, RADAR_CALIBRATIONS, calibrated
from radar2lidar.simulation.realism import cross_modal_measure, real_oxford_scans, sweeps_at_poses

FAR = (40.0, 80.0)  # metres: where the original model's far field was receiver noise only


def lifted_azimuths(sweeps: np.ndarray, resolution: float) -> dict[str, float]:
    """Azimuths whose 20th-percentile code over FAR stands > 6 codes above the sweep's median
    azimuth: streak-like lifts of a whole azimuth, per sweep, with their width and level."""
    lo_bin, hi_bin = (int(r / resolution) for r in FAR)
    far = sweeps[:, :, lo_bin:hi_bin].astype(np.float64)
    weak = np.percentile(far, 20, axis=2)
    lifted = weak - np.median(weak, axis=1, keepdims=True) > 6
    median = np.median(far, axis=2)
    levels = (median - np.median(median, axis=1, keepdims=True))[lifted]
    edges = np.diff(np.pad(lifted.astype(np.int8), ((0, 0), (1, 1))), axis=1)
    widths = np.nonzero(edges == -1)[1] - np.nonzero(edges == 1)[1]
    strong = np.sort(sweeps[:, :, int(3 / resolution) : hi_bin], axis=2)[:, :, -40]
    return {
        "lifted azimuths per sweep": float(lifted.sum(axis=1).mean()),
        "share of lifts 1-3 azimuths wide": float((widths <= 3).mean()) if len(widths) else 0.0,
        "lift level above floor, median": float(np.median(levels)) if len(levels) else 0.0,
        "far floor (median code)": float(np.median(median)),
        "corr(40th strongest bin, weak far bins)": float(
            np.corrcoef(strong.ravel(), weak.ravel())[0, 1]
        ),
        "far codes p75": float(np.percentile(sweeps[:, :, int(30 / resolution) : hi_bin], 75)),
        "far codes p90": float(np.percentile(sweeps[:, :, int(30 / resolution) : hi_bin], 90)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("out", type=Path, help="a finished simulate --compare-real --map folder")
    ap.add_argument("--real", type=Path, default=Path("../shared/real/oxford-radar-partial"))
    ap.add_argument("--map", type=Path, default=Path("../shared/real/maps/oxford/map.yaml"))
    args = ap.parse_args()
    sim = load_config("paper", args.out / "config.yaml", environ={}).simulation  # saved in full
    db_path = args.out / "prepared" / "session_00_map_frame.npz"
    db, q = load_sessions(db_path, args.out / "real_queries.npz")
    lidar = db.lidar_images()
    world = world_of_map(sim, load_occupancy_map(args.map))
    seq = OxfordSequence(args.real, lidar="none")
    scans = [seq.radar(i) for i in range(len(seq))]
    real = real_oxford_scans(args.real)
    res = OXFORD_RADAR_MODEL.range_resolution
    # the sensor of the database frame nearest each real scan: the frame's own lidar centre
    _, near = cKDTree(db.poses[:, :2]).query(q.poses[:, :2])
    mount = open_sequence(args.out / "simulation" / "session_00").radar_mount
    frame = db.poses[near]
    c, s = np.cos(frame[:, 2]), np.sin(frame[:, 2])
    sensor = np.column_stack(
        [frame[:, 0] + c * mount.x - s * mount.y, frame[:, 1] + s * mount.x + c * mount.y,
         frame[:, 2] + mount.yaw]
    )  # fmt: skip
    keys = ("true_distance", "margin", "mean", "p99", "bright_near_lidar")
    print("1. cross-modal measure (means over the scans)")
    print(f"   {'radar':44s}" + "".join(f"{k:>18s}" for k in keys))
    rows = [("real scans", cross_modal_measure(q.radar_images(), q.poses, lidar, db.poses))]
    stats = {"real scans": lifted_azimuths(real, res)}
    for name in RADAR_CALIBRATIONS:
        model = replace(
            calibrated(OXFORD_RADAR_MODEL, name),
            sub_rays=sim.radar_sub_rays,
            echo_range=sim.radar_echo_range,
        )
        for where, poses in (
            ("at the real scans' poses", q.poses),
            ("on the nearest frame", sensor),
        ):
            sweeps = sweeps_at_poses(world, poses, model, sim.seed)
            images = twin_images(scans, sweeps, q.config)
            rows.append((f"{name}, {where}", cross_modal_measure(images, poses, lidar, db.poses)))
            if where.startswith("at"):
                stats[name] = lifted_azimuths(sweeps, res)
    for label, m in rows:
        print(f"   {label:44s}" + "".join(f"{m['mean'][k]:18.3f}" for k in keys))
    print("2. raw sweeps, codes (0-255)")
    print(f"   {'statistic':44s}" + "".join(f"{k:>18s}" for k in stats))
    for key in stats["real scans"]:
        print(f"   {key:44s}" + "".join(f"{v[key]:18.2f}" for v in stats.values()))


if __name__ == "__main__":
    main()
