"""Benchmark `prepare`: frames/s with 1 and 2 workers, cost relative to just reading the raw
files, the speed-up of per-keyframe voxel reuse over re-voxelising each window from raw scans,
and linear growth with sequence length.

Data: a drive in the MulRan layout (radar PNGs, Ouster .bin, global_pose.csv) from the simulator
(`--source sim`, default) or from the test suite's synthetic generator (`--source synthetic`),
read through the real MulRan reader, so file decoding is measured as in real use; the scaling
part uses in-memory synthetic sequences of 1k, 2k and 4k frames.

    python benchmarks/bench_prepare.py                       # everything (~5 min on 2 cores)
    python benchmarks/bench_prepare.py --frames 100 --scaling 500,1000
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from preprocessing_util import open_synthetic, write_mulran_scene, write_synthetic  # noqa: E402

from radar2lidar.config import RepresentationConfig  # noqa: E402
from radar2lidar.datasets.factory import open_sequence  # noqa: E402
from radar2lidar.geometry import compose  # noqa: E402
from radar2lidar.preprocessing.polar_images import lidar_scan_context  # noqa: E402
from radar2lidar.preprocessing.prepare import prepare_sequence  # noqa: E402
from radar2lidar.preprocessing.submaps import (  # noqa: E402
    SubmapAccumulator,
    plan_submaps,
    voxelise,
)

SCENE = {"wall_spacing": 0.15, "walls": 250}  # ~25k lidar points per scan, like an HDL-32


def timed(fn, *args, **kwargs) -> tuple[float, object]:
    t = time.perf_counter()
    out = fn(*args, **kwargs)
    return time.perf_counter() - t, out


def cpu_timed(fn, *args, **kwargs) -> tuple[float, float]:
    """(wall, CPU) seconds of an in-process call; CPU time is what a busy shared machine
    distorts least, so the ratios below are given on both."""
    w, c = time.perf_counter(), time.process_time()
    fn(*args, **kwargs)
    return time.perf_counter() - w, time.process_time() - c


def read_everything(root: Path) -> int:
    seq = open_sequence(root)
    for i in range(len(seq)):
        seq.radar(i)
    for k in range(len(seq.lidar_timestamps)):
        seq.lidar_scan(k)
    return len(seq)


def naive_submap(seq, cfg, plan, i) -> np.ndarray:
    """What reuse avoids: re-read, band, voxelise and transform every raw scan of the window."""
    m = seq.radar_mount
    rp = compose(seq.poses[i], np.array([m.x, m.y, m.yaw]))
    parts = []
    for kk in range(plan.lo[i], plan.hi[i]):
        k = plan.keyframes[kk]
        pts = seq.lidar_scan(k).astype(np.float64)
        z = pts[:, 2] - m.z
        band = (z >= cfg.height_band[0]) & (z <= cfg.height_band[1])
        cent = voxelise(np.column_stack([pts[band, :2], z[band]]), cfg.voxel_size)
        world = compose(np.broadcast_to(seq.lidar_poses[k], (len(cent), 3)), cent)
        world[:, 2] = cent[:, 2]
        parts.append(world)
    world = np.concatenate(parts)
    c, s = np.cos(rp[2]), np.sin(rp[2])
    dx, dy = world[:, 0] - rp[0], world[:, 1] - rp[1]
    local = np.column_stack([c * dx + s * dy, -s * dx + c * dy, world[:, 2]])
    return voxelise(local, cfg.voxel_size)


def make_drive(work: Path, frames: int, source: str) -> Path:
    """The simulator's MulRan-layout drive (paper lidar: HDL-32 at 10 Hz), or the synthetic one."""
    if source == "synthetic":
        write_mulran_scene(work / "KAIST_sim", frames=frames, **SCENE)
        return work / "KAIST_sim"
    from radar2lidar.config import load_config
    from radar2lidar.simulation.api import simulate

    sets = ["simulation.sessions=1", "simulation.layout=mulran", f"simulation.max_frames={frames}"]
    sets.append(f"simulation.route_length={frames * 2.5 + 100}")
    return simulate(load_config("paper", overrides=sets).simulation, work / "sim", progress=False)[
        0
    ]


def bench_mulran(work: Path, frames: int, cfg: RepresentationConfig, source: str) -> dict:
    t_write, root = timed(make_drive, work, frames, source)
    n = len(open_sequence(root))
    t_read, c_read = cpu_timed(read_everything, root)
    res = {"source": source, "frames": n, "write_s": round(t_write, 1), "read_s": round(t_read, 2)}
    res["lidar_scans"] = len(open_sequence(root).lidar_timestamps)
    res["read_cpu_s"] = round(c_read, 2)
    t1, c1 = cpu_timed(prepare_sequence, root, work / "out_w1", cfg, workers=1, progress=False)
    res["prepare_w1_s"], res["prepare_w1_cpu_s"] = round(t1, 2), round(c1, 2)
    t2, _ = timed(prepare_sequence, root, work / "out_w2", cfg, workers=2, progress=False)
    res["prepare_w2_s"] = round(t2, 2)
    res["frames_per_s_w1"] = round(n / t1, 1)
    res["frames_per_s_w2"] = round(n / t2, 1)
    res["prepare_over_read_w1_wall"] = round(t1 / t_read, 2)
    res["prepare_over_read_w1_cpu"] = round(c1 / c_read, 2)
    res["prepare_over_read_w2_wall"] = round(t2 / t_read, 2)
    res["load_average_1min"] = round(os.getloadavg()[0], 1)
    # Submaps + lidar images alone: per-keyframe reuse vs the naive window rebuild.
    seq = open_sequence(root)
    plan = plan_submaps(seq, cfg)
    idx = np.arange(len(seq))

    def ours():
        acc = SubmapAccumulator(seq, cfg, plan, idx)
        for i in idx:
            lidar_scan_context(acc.submap(int(i)), cfg)

    t_ours, _ = timed(ours)
    sample = idx[:: max(1, len(idx) // 5)][:5]
    t_naive, _ = timed(
        lambda: [lidar_scan_context(naive_submap(seq, cfg, plan, i), cfg) for i in sample]
    )
    res["submap_ms_per_frame"] = round(1e3 * t_ours / len(idx), 1)
    res["naive_submap_ms_per_frame"] = round(1e3 * t_naive / len(sample), 1)
    res["reuse_speedup"] = round((t_naive / len(sample)) / (t_ours / len(idx)), 1)
    res["mean_window_keyframes"] = round(float(np.mean(plan.hi - plan.lo)), 1)
    return res


def bench_scaling(work: Path, sizes: list[int], cfg: RepresentationConfig) -> list[dict]:
    rows = []
    for n in sizes:
        src = write_synthetic(work / f"syn_{n}", frames=n, lidar_hz=4.0)
        t, c = cpu_timed(
            prepare_sequence, src, work / f"syn_out_{n}", cfg, opener=open_synthetic, progress=False
        )
        rows.append(
            {
                "frames": n,
                "prepare_s": round(t, 2),
                "cpu_s": round(c, 2),
                "cpu_ms_per_frame": round(1e3 * c / n, 2),
                "load_average_1min": round(os.getloadavg()[0], 1),
            }
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--frames", type=int, default=200, help="frames of the MulRan-layout drive")
    ap.add_argument("--source", choices=["sim", "synthetic"], default="sim", help="that drive")
    ap.add_argument("--scaling", default="1000,2000,4000", help="in-memory sizes ('' to skip)")
    ap.add_argument("--json", type=Path, help="also write the results here")
    args = ap.parse_args()
    cfg = RepresentationConfig()
    work = Path(tempfile.mkdtemp(prefix="bench_prepare_"))
    try:
        results: dict = {"mulran_layout": bench_mulran(work, args.frames, cfg, args.source)}
        print(json.dumps(results, indent=1), flush=True)
        sizes = [int(s) for s in args.scaling.split(",") if s]
        if sizes:
            rows = bench_scaling(work, sizes, cfg)
            results["scaling"] = rows
            results["scaling_cpu_ratio_last_over_first"] = round(
                rows[-1]["cpu_s"] / rows[0]["cpu_s"], 2
            )
            results["size_ratio_last_over_first"] = round(sizes[-1] / sizes[0], 2)
        print(json.dumps(results, indent=1))
        if args.json:
            args.json.write_text(json.dumps(results, indent=1) + "\n")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
