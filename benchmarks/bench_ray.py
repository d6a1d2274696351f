"""Benchmark `prepare --ray` against `prepare --workers` (a spawned process pool): frames/s of
one MulRan-layout drive with 1, 2 and 4 workers each, and the overheads: starting and stopping
Ray's local instance, and, measured apart, spawning the pool's processes (inside its runs).

Every run prepares the same drive into a fresh folder through the real MulRan reader, and the
prepared files are checked to be byte-identical across all runs. Runs alternate pool and Ray at
each worker count (pool first unless --ray-first), so a change in the machine's load hits both
alike. Ray gives each one-CPU task OMP_NUM_THREADS=1 unless it is set; set it to compare alike.

    python benchmarks/bench_ray.py                        # 384 frames, chunks of 48 (~5 min)
    OMP_NUM_THREADS=1 python benchmarks/bench_ray.py --ray-first
    python benchmarks/bench_ray.py --frames 192 --workers 1,2
    python benchmarks/bench_ray.py --cpu-check              # one chunk loop's CPU time, both ways
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from bench_prepare import make_drive  # noqa: E402

from radar2lidar.cluster import ray_session  # noqa: E402
from radar2lidar.config import RepresentationConfig  # noqa: E402
from radar2lidar.datasets.factory import open_sequence  # noqa: E402
from radar2lidar.io_utils import spawn_pool  # noqa: E402
from radar2lidar.preprocessing.prepare import chunk_arrays, prepare_sequence  # noqa: E402
from radar2lidar.preprocessing.prepare_ray import prepare_on_ray  # noqa: E402
from radar2lidar.preprocessing.source import open_dataset_default  # noqa: E402


def quiet(_message: str) -> None:
    pass


def run_pool(root: Path, out: Path, cfg: RepresentationConfig, workers: int, chunk: int) -> float:
    t = time.perf_counter()
    prepare_sequence(root, out, cfg, workers=workers, progress=False, log=quiet, chunk_frames=chunk)
    return time.perf_counter() - t


def _import_prepare(_: int) -> int:
    import radar2lidar.preprocessing.prepare  # noqa: F401  (what a pool worker imports first)

    return os.getpid()


def pool_start(workers: int) -> float:
    """Seconds to spawn `workers` pool processes and import prepare in each: the part of a
    pool run that is start-up, as Ray's start is (Ray starts its workers in ray.init)."""
    t = time.perf_counter()
    with spawn_pool(workers) as pool:
        pids = set(pool.map(_import_prepare, range(4 * workers)))
    assert len(pids) <= workers
    return time.perf_counter() - t


def run_ray(
    root: Path, out: Path, cfg: RepresentationConfig, workers: int, chunk: int
) -> dict[str, float]:
    """Seconds to start the local instance, prepare, and shut it down."""
    t0 = time.perf_counter()
    with ray_session(cpus=workers):
        t1 = time.perf_counter()
        prepare_on_ray([root], out, cfg, progress=False, log=quiet, chunk_frames=chunk)
        t2 = time.perf_counter()
    t3 = time.perf_counter()
    return {"start_s": t1 - t0, "run_s": t2 - t1, "stop_s": t3 - t2}


def _chunk_cpu(root: Path, cfg: RepresentationConfig, spans: list[tuple[int, int]]) -> dict:
    """CPU and wall seconds of computing `spans` one after another in this process."""
    c, w = time.process_time(), time.perf_counter()
    for s, e in spans:
        chunk_arrays(open_dataset_default, root, cfg, s, e, False)
    return {"cpu_s": round(time.process_time() - c, 2), "wall_s": round(time.perf_counter() - w, 2)}


def cpu_check(root: Path, cfg: RepresentationConfig, chunk: int) -> dict:
    """The same chunks in this process and in one Ray task: whether a task's work costs the
    same CPU time (wall times on a busy machine say little)."""
    n = len(open_sequence(root))
    spans = [(s, min(s + chunk, n)) for s in range(0, n, chunk)]
    res = {"in_process": _chunk_cpu(root, cfg, spans)}
    with ray_session(cpus=1) as ray:
        res["ray_task"] = ray.get(ray.remote(_chunk_cpu).remote(root, cfg, spans))
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--frames", type=int, default=384, help="radar frames of the drive")
    ap.add_argument("--chunk-frames", type=int, default=48, help="frames per chunk (task)")
    ap.add_argument("--workers", default="1,2,4", help="worker counts to compare")
    ap.add_argument("--source", choices=["sim", "synthetic"], default="synthetic")
    ap.add_argument("--ray-first", action="store_true", help="run Ray before the pool each time")
    ap.add_argument("--cpu-check", action="store_true", help="only compare chunk CPU time")
    ap.add_argument("--json", type=Path, help="also write the results here")
    args = ap.parse_args()
    logging.getLogger("ray").setLevel(logging.WARNING)
    cfg = RepresentationConfig()
    work = Path(tempfile.mkdtemp(prefix="bench_ray_"))
    try:
        root = make_drive(work, args.frames, args.source)
        if args.cpu_check:
            print(json.dumps(cpu_check(root, cfg, args.chunk_frames)))
            return
        n = len(open_sequence(root))
        res: dict = {
            "source": args.source,
            "frames": n,
            "chunks": -(-n // args.chunk_frames),
            "cores": os.cpu_count(),
            "ray_first": args.ray_first,
            "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
            "runs": [],
        }
        reference = None
        for w in [int(s) for s in args.workers.split(",")]:
            if args.ray_first:
                ray_t = run_ray(root, work / f"ray_{w}", cfg, w, args.chunk_frames)
            pool_s = run_pool(root, work / f"pool_{w}", cfg, w, args.chunk_frames)
            if not args.ray_first:
                ray_t = run_ray(root, work / f"ray_{w}", cfg, w, args.chunk_frames)
            start_s = pool_start(w) if w > 1 else 0.0  # one worker runs in-process
            for out in (work / f"pool_{w}", work / f"ray_{w}"):
                data = (out / f"{root.name}.npz").read_bytes()
                reference = reference or data
                assert data == reference, f"{out}: prepared file differs from the first run's"
            total = ray_t["start_s"] + ray_t["run_s"] + ray_t["stop_s"]
            row = {
                "workers": w,
                "pool_s": round(pool_s, 2),
                "pool_frames_per_s": round(n / pool_s, 1),
                "pool_start_s": round(start_s, 2),
                "ray_run_s": round(ray_t["run_s"], 2),
                "ray_frames_per_s": round(n / ray_t["run_s"], 1),
                "ray_start_s": round(ray_t["start_s"], 2),
                "ray_stop_s": round(ray_t["stop_s"], 2),
                "ray_frames_per_s_with_start_stop": round(n / total, 1),
                "ray_run_over_pool": round(ray_t["run_s"] / pool_s, 2),
                "load_average_1min": round(os.getloadavg()[0], 1),
            }
            res["runs"].append(row)
            print(json.dumps(row), flush=True)
        res["byte_identical"] = True
        print(json.dumps(res, indent=1))
        if args.json:
            args.json.write_text(json.dumps(res, indent=1) + "\n")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
