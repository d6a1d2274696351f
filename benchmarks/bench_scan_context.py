"""Scan Context speed: all 120 shifts at once (FFT, batched) against the original per-shift loop.

Both compute the same distances (checked here, and proven in tests/test_scan_context.py). The
ratio is measured in one run on the same scans, so machine noise affects both alike.

    python benchmarks/bench_scan_context.py [--queries 10 --database 30 --big 600]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from radar2lidar.baselines.scan_context import (
    sc_distance_matrix,
    sc_distance_naive,
    scan_context_retrieve,
)


def scans(rng: np.random.Generator, n: int) -> np.ndarray:
    x = rng.random((n, 40, 120)).astype(np.float32)
    x *= rng.random((n, 1, 120)) > 0.3
    return x * (rng.random(x.shape) > 0.6)


def best_of(fn, repeats: int = 3) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--queries", type=int, default=10)
    ap.add_argument("--database", type=int, default=30)
    ap.add_argument("--big", type=int, default=600, help="side of the all-pairs timing")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    q, db = scans(rng, args.queries), scans(rng, args.database)
    pairs = args.queries * args.database
    device = "cuda" if torch.cuda.is_available() else "cpu"

    t0 = time.perf_counter()
    slow = np.array([[sc_distance_naive(a, b)[0] for b in db] for a in q])
    t_naive = time.perf_counter() - t0
    fast = sc_distance_matrix(q, db)
    assert np.allclose(fast, slow, atol=1e-5), "FFT and naive distances differ"
    t_fft = best_of(lambda: sc_distance_matrix(q, db))
    print(f"device: {device}, torch threads: {torch.get_num_threads()}")
    print(
        f"{pairs} pairs: naive loop {t_naive:.3f} s ({pairs / t_naive:,.0f} pairs/s), "
        f"FFT all-shifts {t_fft:.4f} s ({pairs / t_fft:,.0f} pairs/s): "
        f"speed-up x{t_naive / t_fft:.0f}"
    )

    big = scans(rng, args.big)
    t_big = best_of(lambda: sc_distance_matrix(big, big), repeats=3)
    rate = args.big**2 / t_big
    print(
        f"all pairs {args.big}x{args.big}: {t_big:.2f} s ({rate:,.0f} pairs/s): "
        f"throughput x{rate / (pairs / t_naive):.0f} the naive loop's"
    )
    t_ret = best_of(lambda: scan_context_retrieve(big, big, 0.01), repeats=3)
    print(f"ring-key retrieval, 1 % candidates, {args.big} queries: {t_ret:.3f} s")


if __name__ == "__main__":
    main()
