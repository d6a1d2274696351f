"""`Localizer` latency, one scan at a time as a robot calls it: p50 and p99 per scan for place
and yaw, with the sequence filter, and with metric refinement, against a database of --places
places (place and yaw also without Scan Context's term in the distance, for its cost);
exhaustive Scan Context one scan at a time on the same database in the same run.

The database is `bench_localize.py`'s 750-place town, repeated to --places: each copy's lidar
images turned by a random number of sectors and its poses moved 10 km on, so the copies are
wrong places that cost the search what distinct places would. A turned copy is the same place
to a yaw-invariant search, so recall here means nothing and none is given. The map for
refinement is accumulated from the drive's lidar, as `localize` does for a prepared database.

    python benchmarks/bench_localizer.py [--work bench_localize --places 10000 --queries 200]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch
from bench_localize import database

from radar2lidar.config import load_config
from radar2lidar.datasets.factory import open_sequence
from radar2lidar.localization.sequence import step_lengths
from radar2lidar.pipelines.localize import LocalizeOptions
from radar2lidar.pipelines.localizer import Localizer
from radar2lidar.preprocessing.store import load_prepared, save_prepared

COPY_OFFSET_M = 10_000.0


def repeated(path: Path, places: int, out: Path) -> Path:
    """The database at `path` repeated to `places` rows (see the module's docstring)."""
    if out.is_file() and len(load_prepared(out)) == places:
        return out
    seq = load_prepared(path)
    rows = np.arange(places) % len(seq)
    copy = np.arange(places) // len(seq)
    big = seq.select(rows, seq.name)
    big.source = seq.source
    turn = np.random.default_rng(0).integers(0, seq.config.sectors, copy.max() + 1)
    turn[0] = 0  # the first copy is the true database
    for k in range(1, copy.max() + 1):
        mine = copy == k
        big.lidar_sc[mine] = np.roll(big.lidar_sc[mine], turn[k], axis=2)
        big.radar_sc[mine] = np.roll(big.radar_sc[mine], turn[k], axis=2)
    big.poses = big.poses.copy()
    big.poses[:, 0] += COPY_OFFSET_M * copy
    save_prepared(out, big)
    return out


def latencies(loc: Localizer, seq, steps: np.ndarray, n: int) -> np.ndarray:
    """Seconds per scan over the first `n` scans, after 5 untimed ones."""
    for i in range(5):
        loc.localize(seq.radar(i), step_m=float(steps[i]))
    loc.reset()
    times = []
    for i in range(n):
        scan = seq.radar(i)  # reading the file is the driver's part, not timed
        t = time.perf_counter()
        loc.localize(scan, step_m=float(steps[i]))
        times.append(time.perf_counter() - t)
    return np.array(times)


def summary(times: np.ndarray) -> dict[str, float]:
    return {
        "p50_ms": 1e3 * float(np.percentile(times, 50)),
        "p99_ms": 1e3 * float(np.percentile(times, 99)),
        "mean_ms": 1e3 * float(times.mean()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("bench_localize"))
    ap.add_argument("--places", type=int, default=10_000)
    ap.add_argument("--queries", type=int, default=200, help="scans timed, one at a time")
    ap.add_argument("--sequence", type=int, default=5, help="scans the stateful filter fuses")
    ap.add_argument("--scan-context-queries", type=int, default=10)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    db_path, query_dir = database(args.work)
    db_big = repeated(db_path, args.places, args.work / f"database_{args.places}.npz")
    seq = open_sequence(query_dir)
    steps = step_lengths(seq.poses)
    n = min(args.queries, len(seq))
    cache = args.work / f"localizer_{args.places}"
    result: dict = {
        "machine": {"cpus": os.cpu_count(), "torch_threads": torch.get_num_threads()},
        "places": args.places,
        "queries": n,
    }
    cfg = load_config("cpu")  # as `Localizer.open` defaults to
    no_term = cfg.evaluation.model_copy(update={"rerank_scan_context_weight": 0.0})
    embeddings_only = cfg.model_copy(update={"evaluation": no_term})
    sequence = f"place_and_yaw_sequence_{args.sequence}"
    for name, opts, config in [
        ("place_and_yaw", LocalizeOptions(refine=False), cfg),
        ("place_and_yaw_without_scan_context_term", LocalizeOptions(refine=False), embeddings_only),
        ("with_refinement", LocalizeOptions(refine=True), cfg),
        (sequence, LocalizeOptions(refine=False, sequence=args.sequence), cfg),
        ("scan_context_place_and_yaw", LocalizeOptions(method="scan-context", refine=False), cfg),
    ]:
        loc = Localizer.open(db_big, options=opts, config=config, cache=cache)
        k = args.scan_context_queries if opts.method == "scan-context" else n
        result[name] = {**summary(latencies(loc, seq, steps, k)), "scans": k}
    result["scan_context_term_cost_p50"] = (
        result["place_and_yaw"]["p50_ms"]
        / result["place_and_yaw_without_scan_context_term"]["p50_ms"]
    )
    result["scan_context_over_joint_p50"] = (
        result["scan_context_place_and_yaw"]["p50_ms"] / result["place_and_yaw"]["p50_ms"]
    )
    print(json.dumps(result, indent=2))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
