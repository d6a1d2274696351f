"""Benchmark `fileio.read_points_bin` on one simulated lidar scan per layout (MulRan N x 4,
Oxford 4 x N, Boreas N x 6), optionally against another version of fileio.py, in one run.

    git show <commit>:src/radar2lidar/datasets/fileio.py > /tmp/fileio_old.py
    python benchmarks/bench_point_files.py --old /tmp/fileio_old.py
"""

from __future__ import annotations

import argparse
import importlib.util
import shutil
import tempfile
import time
from pathlib import Path

import radar2lidar.datasets.fileio as current
from radar2lidar.config import load_config
from radar2lidar.simulation.api import simulate

FORMATS = {"mulran": (False, 4), "oxford": (True, 4), "boreas": (False, 6)}  # channel-major, fields


def best_ms(read, path: Path, channel_major: bool, fields: int, rounds: int = 5) -> float:
    best = float("inf")
    for _ in range(rounds):
        t = time.perf_counter()
        for _ in range(10):
            read(path, channel_major=channel_major, fields=fields)
        best = min(best, (time.perf_counter() - t) / 10 * 1e3)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", type=Path, help="another fileio.py to time beside the current one")
    args = ap.parse_args()
    versions = {"current": current}
    if args.old:
        spec = importlib.util.spec_from_file_location("fileio_old", args.old)
        old = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(old)
        versions = {"old": old, **versions}
    scratch = Path(tempfile.mkdtemp(prefix="bench_points_"))
    try:
        cfg = load_config("cpu", overrides=["simulation.sessions=1", "simulation.max_frames=2",
                                            "simulation.route_length=100"]).simulation  # fmt: skip
        for layout, (channel_major, fields) in FORMATS.items():
            sim = cfg.model_copy(update={"layout": layout})
            drive = simulate(sim, scratch / layout, progress=False, workers=1)[0]
            path = sorted(drive.rglob("*.bin"))[0]
            n = len(current.read_points_bin(path, channel_major, fields))
            times = {k: best_ms(m.read_points_bin, path, channel_major, fields)
                     for k, m in versions.items()}  # fmt: skip
            line = ", ".join(f"{k} {v:.2f} ms" for k, v in times.items())
            ratio = f", {times['old'] / times['current']:.1f}x" if "old" in times else ""
            print(f"{layout}: {n} points, {line}{ratio}")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
