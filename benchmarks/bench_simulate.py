"""Simulator speed: a two-session town drive, frames/s per sensor and cost relative to disk.

Default: 2 km per session at 4 Hz radar (~10 m/s), HDL-32E lidar at 10 Hz (1800 columns), MulRan
layout, written to a temporary folder that is deleted afterwards. The same bytes are then
written again as raw files of the same sizes (no simulation, no encoding) in the same run, so
"x disk" says how many times slower simulating is than only writing its output.

    python benchmarks/bench_simulate.py            # full benchmark (target: < 5 min, 2 cores)
    python benchmarks/bench_simulate.py --quick    # 300 m, one minute or less
    python benchmarks/bench_simulate.py --preset cpu     # the demo's drive: 1.5 km, 4 Hz lidar
    python benchmarks/bench_simulate.py --radar-models 60   # radar sweep cost, both models

A map world (a real occupancy map and a real drive): the per-sensor rates and where the time
goes (in one process, so the timers see every stage), then the wall time as `simulate` runs it
(the lidar in a second process on a spare core), then the same with the reference paths (every
segment cast, first surfaces in numpy, the lidar in the same process), in the same run:

    python benchmarks/bench_simulate.py --map ../shared/real/maps/oxford/map.yaml \
        --poses ../shared/real/maps/oxford/poses_seq01.txt --first 400 --stride 2
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

import radar2lidar.simulation.api as api
import radar2lidar.simulation.session_run as session_run
import radar2lidar.simulation.writers as writers
from radar2lidar.config import load_config


class Timer:
    def __init__(self) -> None:
        self.seconds = 0.0
        self.calls = 0

    def wrap(self, fn):
        def timed(*args, **kwargs):
            t = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - t
                self.calls += 1

        return timed


def compare_radar_models(cfg, sweeps: int) -> None:
    """Milliseconds per radar sweep of the original and the calibrated model, interleaved
    sweep by sweep at the same poses of the same town drive, so load affects both alike."""
    from dataclasses import replace

    from radar2lidar.simulation.jobs import town_jobs
    from radar2lidar.simulation.radar import RadarSimulator
    from radar2lidar.simulation.radar_model import RADAR_CALIBRATIONS, calibrated
    from radar2lidar.simulation.world import World
    from radar2lidar.simulation.writers import WRITERS

    job = town_jobs(cfg)[0][0]
    writer = WRITERS[cfg.layout]
    t, poses = job.drive.sample(cfg.radar_rate_hz)
    t0 = int(job.drive.times_us[0])
    sims = {
        name: RadarSimulator(
            replace(
                calibrated(writer.radar_model, name),
                sub_rays=cfg.radar_sub_rays,
                echo_range=cfg.radar_echo_range,
            ),
            cfg.seed,
        )
        for name in RADAR_CALIBRATIONS
    }
    ms: dict[str, list[float]] = {name: [] for name in sims}
    for k in np.linspace(0, len(poses) - 1, sweeps + 1).astype(int):
        scene = World.concat([job.world, job.actors.world_at((t[k] - t0) / 1e6)])
        for name, sim in sims.items():
            t1 = time.perf_counter()
            sim.sweep(scene, (poses[k, 0], poses[k, 1]), poses[k, 2], 2.0)
            ms[name].append((time.perf_counter() - t1) * 1e3)
    base = np.median(ms["original"][1:])  # the first sweep of each compiles nothing but warms
    for name, values in ms.items():
        med = np.median(values[1:])
        print(f"  {name:10s} {med:6.1f} ms/sweep (median of {sweeps})  {med / base:.3f} x original")


def bench_map(args: argparse.Namespace) -> None:
    """Frames/s and stage times of a drive through a map world, and its wall time against the
    reference paths."""
    import functools

    import radar2lidar.simulation.lidar as lidar
    import radar2lidar.simulation.radar as radar
    import radar2lidar.simulation.raycast as raycast

    sets = ["simulation.world=map", f"simulation.stride={args.stride}"]
    cfg = load_config(args.preset, overrides=sets + [f"simulation.layout={args.layout}"])
    cfg = cfg.simulation
    scratch = Path(tempfile.mkdtemp(prefix="bench_simulate_", dir=args.dir))
    poses = scratch / "poses.txt"
    lines = args.poses.read_text().splitlines()
    poses.write_text("\n".join(lines[: args.first] if args.first else lines) + "\n")
    stages = {
        "radar sweep": (session_run.RadarSimulator, "sweep"),
        "lidar scan": (session_run, "simulate_lidar"),
        "cast (both sensors)": (raycast, "_cast"),
        "radar: facet brightness": (radar, "facet_brightness"),
        "radar: beam deposit": (radar, "_deposit"),
        "radar: compose": (radar, "_compose"),
        "lidar: first surfaces": (lidar, "_first_surfaces"),
        "radar PNG + write": (writers.WRITERS[cfg.layout], "write_radar"),
        "lidar write": (writers.WRITERS[cfg.layout], "write_lidar"),
        "map world (once)": (api, "map_jobs"),
    }
    timers = {name: Timer() for name in stages}
    originals = {name: getattr(obj, attr) for name, (obj, attr) in stages.items()}

    def run(name: str, workers: int | None) -> float:
        t = time.perf_counter()
        api.simulate(cfg, scratch / name, map_yaml=args.map, pose_files=[poses], workers=workers)
        return time.perf_counter() - t

    try:
        for name, (obj, attr) in stages.items():
            setattr(obj, attr, timers[name].wrap(originals[name]))
        one_process = run("timed", 1)
        for name, (obj, attr) in stages.items():
            setattr(obj, attr, originals[name])
        fast = run("fast", None)
        # the reference paths: every segment tested, first surfaces in numpy, one process
        radar.cast = lidar.cast = functools.partial(raycast.cast, indexed=False)
        lidar._first_surfaces = lidar.first_surfaces_reference
        reference = run("reference", 1)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    n_radar, n_lidar = timers["radar sweep"].calls, timers["lidar scan"].calls
    print(
        f"\nmap world {args.map} ({len(lines)} poses, first {args.first or len(lines)}, stride "
        f"{args.stride}), preset {args.preset}, layout {args.layout}, {os.cpu_count()} cores"
    )
    for name, tm in timers.items():
        per = tm.seconds / max(1, tm.calls) * 1e3
        print(f"  {name:26s} {tm.seconds:7.2f} s  {tm.calls:6d} calls  {per:7.2f} ms/call")
    print(
        f"  radar {n_radar} frames {n_radar / timers['radar sweep'].seconds:.1f} "
        f"frames/s, lidar {n_lidar} frames "
        f"{n_lidar / timers['lidar scan'].seconds:.1f} frames/s (simulation only)"
    )
    frames = n_radar + n_lidar
    print(f"  one process, timed: {one_process:.1f} s")
    print(f"  as simulate runs it: {fast:.1f} s, {frames / fast:.1f} frames/s")
    print(f"  reference paths:     {reference:.1f} s  ({reference / fast:.2f} x slower)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="300 m per session")
    ap.add_argument(
        "--preset", default="paper", help="'cpu': the demo's drive (1.5 km, 4 Hz lidar)"
    )
    ap.add_argument("--route-length", type=float, default=None, help="default 2000 (paper)")
    ap.add_argument("--sessions", type=int, default=2)
    ap.add_argument("--lidar-rate", type=float, default=None, help="default 10 Hz (paper)")
    ap.add_argument("--lidar-columns", type=int, default=None, help="default: preset (1800)")
    ap.add_argument("--layout", default="mulran", choices=["mulran", "oxford"])
    ap.add_argument("--dir", type=Path, default=None, help="scratch folder (default: temp)")
    ap.add_argument(
        "--workers", type=int, default=None,
        help="sessions at once (default: one per core, as simulate); per-sensor rates need 1",
    )  # fmt: skip
    ap.add_argument("--radar-model", default=None, help="simulation.radar_model (default: config)")
    ap.add_argument(
        "--radar-models", type=int, default=0, metavar="N",
        help="only time N radar sweeps of each radar model, interleaved",
    )  # fmt: skip
    ap.add_argument("--map", type=Path, default=None, help="a map.yaml: the map-world case")
    ap.add_argument("--poses", type=Path, default=None, help="the map world's pose file")
    ap.add_argument("--first", type=int, default=400, help="poses of --poses used (0: all)")
    ap.add_argument("--stride", type=int, default=2, help="every k-th pose (map world)")
    args = ap.parse_args()
    if args.map is not None:
        if args.poses is None:
            ap.error("--map needs --poses")
        bench_map(args)
        return
    sets = [f"simulation.sessions={args.sessions}", f"simulation.layout={args.layout}"]
    if args.radar_model:
        sets.append(f"simulation.radar_model={args.radar_model}")
    if args.quick:
        sets.append("simulation.route_length=300")
    elif args.route_length:
        sets.append(f"simulation.route_length={args.route_length}")
    if args.lidar_rate:
        sets.append(f"simulation.lidar_rate_hz={args.lidar_rate}")
    if args.lidar_columns:
        sets.append(f"simulation.lidar_columns={args.lidar_columns}")
    cfg = load_config(args.preset, overrides=sets).simulation
    length = cfg.route_length
    if args.radar_models:
        print(f"radar sweeps, {cfg.layout} layout, {cfg.radar_sub_rays} sub-rays, {length:.0f} m")
        compare_radar_models(cfg, args.radar_models)
        return

    radar_t, lidar_t, radar_w, lidar_w = Timer(), Timer(), Timer(), Timer()
    session_run.RadarSimulator.sweep = radar_t.wrap(session_run.RadarSimulator.sweep)
    session_run.simulate_lidar = lidar_t.wrap(session_run.simulate_lidar)
    sizes: list[int] = []
    for cls in writers.WRITERS.values():
        cls.write_radar = radar_w.wrap(cls.write_radar)
        cls.write_lidar = lidar_w.wrap(cls.write_lidar)

    scratch = Path(tempfile.mkdtemp(prefix="bench_simulate_", dir=args.dir))
    try:
        t0 = time.perf_counter()
        paths = api.simulate(cfg, scratch / "sim", progress=True, workers=args.workers)
        total = time.perf_counter() - t0
        for p in paths:
            sizes += [f.stat().st_size for f in p.rglob("*") if f.is_file()]
        written = sum(sizes)
        # The same bytes, written as plain files of the same sizes: the disk's share alone.
        raw_dir = scratch / "raw"
        raw_dir.mkdir()
        blob = np.random.default_rng(0).integers(0, 255, max(sizes), dtype=np.uint8).tobytes()
        t1 = time.perf_counter()
        for k, n in enumerate(sizes):
            with open(raw_dir / f"{k}.bin", "wb") as f:
                f.write(blob[:n])
        raw = time.perf_counter() - t1
    finally:
        shutil.rmtree(scratch, ignore_errors=True)

    cores = os.cpu_count()
    print(
        f"\nsimulate: {args.sessions} sessions x {length:.0f} m, layout {args.layout}, "
        f"lidar {cfg.lidar_model} {cfg.lidar_columns or 1800} columns at {cfg.lidar_rate_hz} Hz,"
        f" radar {cfg.radar_model} {cfg.radar_sub_rays} sub-rays, preset {args.preset},"
        f" {cores} cores"
    )
    if radar_t.calls == 0:  # the sessions ran in worker processes, out of these timers' reach
        print("  (per-sensor rates: run with --workers 1)")
    else:
        print(
            f"  radar  {radar_t.calls:5d} frames  {radar_t.calls / radar_t.seconds:7.1f} frames/s "
            f"(+ write {radar_w.seconds / max(1, radar_w.calls) * 1e3:.1f} ms/frame incl. PNG)"
        )
        print(
            f"  lidar  {lidar_t.calls:5d} frames  {lidar_t.calls / lidar_t.seconds:7.1f} frames/s "
            f"(+ write {lidar_w.seconds / max(1, lidar_w.calls) * 1e3:.1f} ms/frame)"
        )
    print(
        f"  total  {total:.1f} s for {written / 1e9:.2f} GB; writing the same bytes alone "
        f"{raw:.1f} s ({written / 1e6 / raw:.0f} MB/s): simulation = {total / raw:.1f} x disk"
    )


if __name__ == "__main__":
    main()
