"""Benchmark the ROS bag reader against the folder reader on one drive: open (index), every radar
frame and every lidar scan read as `prepare` reads them (radar frames in order, each with the
lidar scans up to it), as a ratio bag / MulRan folder measured in the same run; and opening a
drive to read one frame, as `show` does.

One session is simulated in the MulRan layout, then copied scan by scan into a ROS 1 bag and a
ROS 2 bag (SQLite) by the simulator's bag writers, so all three hold the same drive. Each is read
`--repeats` times, interleaved, fresh reader each time, best kept (the machine is noisy).

    python benchmarks/bench_rosbag.py                    # 200 radar frames (~2 min)
    python benchmarks/bench_rosbag.py --frames 50 --json rosbag.json
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from radar2lidar.config import load_config
from radar2lidar.datasets.factory import open_sequence
from radar2lidar.datasets.mulran import MulRanSequence
from radar2lidar.simulation.api import simulate
from radar2lidar.simulation.rosbag_writer import Rosbag1Writer, Rosbag2Writer
from radar2lidar.simulation.writers import MulRanWriter

LAYOUTS = ("mulran", "rosbag1", "rosbag2")


def copy_to_bag(seq: MulRanSequence, writer: Rosbag1Writer) -> None:
    """The drive's scans and its pose file's poses, through a simulator bag writer."""
    for i in range(len(seq)):
        power = np.rint(seq.radar(i).power * 255).astype(np.uint8)
        writer.write_radar(int(seq.timestamps[i]), power)
    for k in range(len(seq.lidar_timestamps)):
        writer.write_lidar(int(seq.lidar_timestamps[k]), seq.lidar_scan(k))
    times, poses = seq._timed_poses
    writer.finish(seq.timestamps, seq.poses, seq.lidar_timestamps, times, poses)


def read_like_prepare(root: Path) -> dict[str, float]:
    """Seconds to open and index, and to read every radar frame and lidar scan."""
    t0 = time.perf_counter()
    seq = open_sequence(root)
    _ = seq.timestamps, seq.poses, seq.lidar_timestamps, seq.lidar_poses
    t1 = time.perf_counter()
    lidar_t, k = seq.lidar_timestamps, 0
    for i in range(len(seq)):
        seq.radar(i)
        while k < len(lidar_t) and lidar_t[k] <= seq.timestamps[i]:
            seq.lidar_scan(k)
            k += 1
    while k < len(lidar_t):
        seq.lidar_scan(k)
        k += 1
    t2 = time.perf_counter()
    return {"open_s": t1 - t0, "read_s": t2 - t1, "total_s": t2 - t0}


def one_frame(root: Path) -> dict[str, float]:
    """Seconds to open a drive and read its middle radar frame, as `show` does."""
    t0 = time.perf_counter()
    seq = open_sequence(root)
    seq.radar(len(seq) // 2)
    return {"one_frame_s": time.perf_counter() - t0}


def size_mb(root: Path) -> float:
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file()) / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200, help="radar frames")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved read rounds (best kept)")
    ap.add_argument("--json", type=Path, help="also write the results here")
    args = ap.parse_args()
    scratch = Path(tempfile.mkdtemp(prefix="bench_rosbag_"))
    try:
        route = max(100.0, 3.0 * args.frames)  # 2.5 m a frame at 10 m/s and 4 Hz
        sets = ["simulation.sessions=1", f"simulation.route_length={route}",
                f"simulation.max_frames={args.frames}"]  # fmt: skip
        cfg = load_config("cpu", overrides=sets).simulation
        t = time.perf_counter()
        folder = simulate(cfg, scratch / "mulran", progress=False, workers=1)[0]
        print(f"simulated {args.frames} frames in {time.perf_counter() - t:.0f} s")
        drives = {"mulran": folder}
        ref = MulRanSequence(folder, utm_origin=MulRanWriter.utm_origin)
        for writer in (Rosbag1Writer, Rosbag2Writer):
            root = scratch / writer.layout / "session_00"
            root.mkdir(parents=True)
            copy_to_bag(ref, writer(root))
            drives[writer.layout] = root
        keys = ("open_s", "read_s", "total_s", "one_frame_s")
        best = {layout: dict.fromkeys(keys, np.inf) for layout in LAYOUTS}
        for _ in range(args.repeats):
            for layout in LAYOUTS:
                timed = read_like_prepare(drives[layout]) | one_frame(drives[layout])
                for key, v in timed.items():
                    best[layout][key] = min(best[layout][key], v)
        n, m = len(ref), len(ref.lidar_timestamps)
        results = {"radar_frames": n, "lidar_scans": m, "layouts": {}}
        print(f"{n} radar frames, {m} lidar scans; best of {args.repeats}")
        head = ("MB", "open s", "read s", "total s", "/ folder", "1 frame s")
        print(f"{'layout':8} " + " ".join(f"{h:>9}" for h in head))
        for layout in LAYOUTS:
            b = best[layout]
            ratio = b["total_s"] / best["mulran"]["total_s"]
            results["layouts"][layout] = {**b, "mb": size_mb(drives[layout]), "ratio": ratio}
            row = (results["layouts"][layout]["mb"], b["open_s"], b["read_s"], b["total_s"])
            row += (ratio, b["one_frame_s"])
            print(f"{layout:8} " + " ".join(f"{v:9.3f}" for v in row))
        if args.json:
            args.json.write_text(json.dumps(results, indent=2) + "\n")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
