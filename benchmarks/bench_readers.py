"""Benchmark the dataset readers on one simulated drive written in every layout: radar frames and
lidar points read per second, and `prepare` frames per second, Boreas against MulRan and Oxford,
measured in one run (the machine is noisy, so compare the ratios). Each layout mounts its lidar
where its dataset does, so scans differ in points: lidar speed is given per point.

The same session (seed, route, frames) is simulated in the MulRan, Oxford and Boreas layouts,
then each folder is read through its real reader (every radar frame and lidar scan, best of
`--repeats` interleaved rounds) and prepared with one worker.

    python benchmarks/bench_readers.py                 # 80 radar frames per layout (~4 min)
    python benchmarks/bench_readers.py --frames 40 --json readers.json
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

from radar2lidar.config import load_config
from radar2lidar.datasets.factory import open_sequence
from radar2lidar.preprocessing.prepare import prepare_sequence
from radar2lidar.simulation.api import simulate

LAYOUTS = ("mulran", "oxford", "boreas")


def read_all(root: Path) -> tuple[float, float, int, int]:
    """(radar seconds, lidar seconds, radar frames, lidar points) reading everything once."""
    seq = open_sequence(root)
    _ = seq.poses, seq.lidar_poses
    t0 = time.perf_counter()
    for i in range(len(seq)):
        seq.radar(i)
    t1 = time.perf_counter()
    points = sum(len(seq.lidar_scan(k)) for k in range(len(seq.lidar_timestamps)))
    return t1 - t0, time.perf_counter() - t1, len(seq), points


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=80, help="radar frames per layout")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved read rounds (best kept)")
    ap.add_argument("--json", type=Path, help="also write the results here")
    args = ap.parse_args()
    scratch = Path(tempfile.mkdtemp(prefix="bench_readers_"))
    try:
        cfg = load_config("cpu", overrides=["simulation.sessions=1", "simulation.route_length=400",
                                            f"simulation.max_frames={args.frames}"])  # fmt: skip
        drives = {}
        for layout in LAYOUTS:
            sim = cfg.simulation.model_copy(update={"layout": layout})
            drives[layout] = simulate(sim, scratch / layout, progress=False, workers=1)[0]
        best: dict[str, list[float]] = {k: [float("inf")] * 2 for k in LAYOUTS}
        counts = {}
        for _ in range(args.repeats):
            for layout in LAYOUTS:
                radar_s, lidar_s, n, m = read_all(drives[layout])
                best[layout] = [min(best[layout][0], radar_s), min(best[layout][1], lidar_s)]
                counts[layout] = (n, m)
        results = {}
        for layout in LAYOUTS:
            t0 = time.perf_counter()
            prepare_sequence(drives[layout], scratch / f"prep_{layout}", cfg.representation,
                             progress=False)  # fmt: skip
            prep_s = time.perf_counter() - t0
            n, m = counts[layout]
            size = sum(f.stat().st_size for f in drives[layout].rglob("*") if f.is_file())
            results[layout] = {
                "radar_frames": n,
                "lidar_points": m,
                "radar_per_s": n / best[layout][0],
                "lidar_mpoints_per_s": m / best[layout][1] / 1e6,
                "prepare_frames_per_s": n / prep_s,
                "megabytes": size / 1e6,
            }
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    base = results["mulran"]
    print(f"one simulated drive, {args.frames} radar frames, best of {args.repeats} reads")
    print("layout   radar/s  Mpt/s  prepare/s    MB   (ratios to MulRan: radar, lidar, prepare)")
    keys = ("radar_per_s", "lidar_mpoints_per_s", "prepare_frames_per_s")
    for layout, r in results.items():
        ratios = [r[k] / base[k] for k in keys]
        print(
            f"{layout:7s} {r['radar_per_s']:8.1f} {r['lidar_mpoints_per_s']:6.2f} "
            f"{r['prepare_frames_per_s']:10.1f} {r['megabytes']:6.1f}   "
            + ", ".join(f"{x:.2f}" for x in ratios)
        )
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
