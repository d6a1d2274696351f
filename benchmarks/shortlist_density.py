"""The shortlist scaled by each place's neighbourhood (issue 22): `evaluation.density_neighbours`
and `evaluation.density_exponent`, chosen on simulated radar only.

This script applies the rule written in docs/benchmarks.md before its results were seen: case A
of `rerank_scan_context.py` (the seq07 re-drive's simulated frames between those
`scale_geometry.py` reports) against the map-built database with 10,000 and 100,000 wrong
places, for each model given, scored by Joint + re-rank's R@1 within 3 m (the evaluation's own
path, every other setting at its default) averaged over the models and both sizes. The best
setting is kept if it beats today's (k = 0) by at least a point, and is then timed one query at
a time at the largest size beside today's. The real scans are never loaded.

    python benchmarks/shortlist_density.py --bench real_bench --cache geometry_places \\
        --towns 85 --checkpoint src/radar2lidar/pretrained/sim2real \\
        --checkpoint aug2_s1/sim2real --checkpoint sig40_s0/sim2real --out density.json
"""

from __future__ import annotations

import itertools
import time

import numpy as np
from rerank_candidates_scale import SIZES, case_a_setup, ms_one_at_a_time, recall

from radar2lidar.config import EvaluationConfig
from radar2lidar.io_utils import write_json_atomic
from radar2lidar.pipelines.descriptors import DescriptorBank, load_embedders

SETTINGS = [(0, 0.5), *itertools.product((10, 50), (0.5, 1.0))]  # (k, a); k = 0: today's code
MARGIN = 1.0  # points of score the best setting must gain over k = 0 to be kept


def name(k: int, a: float) -> str:
    return "off" if k == 0 else f"k={k} a={a:g}"


def setting(cfg: EvaluationConfig, k: int, a: float) -> EvaluationConfig:
    return cfg.model_copy(update={"density_neighbours": k, "density_exponent": a})


def model_case(full: DescriptorBank, base: int, cfg: EvaluationConfig) -> dict:
    """{size: {setting: R@1 %}} for one model, and the seconds its scales took per size."""
    out: dict = {"recall": {}, "scales_s": {}}
    for size in SIZES:
        bank = full.head("database", base + size)
        for k in sorted({k for k, _ in SETTINGS if k}):
            t0 = time.perf_counter()
            bank.place_scales("joint", "database", "lidar", k)
            out["scales_s"][f"{size} k={k}"] = time.perf_counter() - t0
        out["recall"][str(size)] = {}
        for k, a in SETTINGS:
            hit = recall(bank, setting(cfg, k, a))
            out["recall"][str(size)][name(k, a)] = hit
            print(f"  {size:,} wrong places, {name(k, a)}: R@1 {hit:.1f} %")
    return out


def main() -> None:
    args, cfg, sessions, places = case_a_setup(__doc__.split("\n\n")[0])
    fulls, models = {}, {}
    for run in args.checkpoint:
        print(f"{run}: {len(sessions['query'])} seq07 frames")
        fulls[str(run)] = DescriptorBank(sessions, load_embedders({"joint": run}), print)
        models[str(run)] = model_case(fulls[str(run)], places, cfg)
    cells = [m["recall"][str(s)] for m in models.values() for s in SIZES]
    score = {name(*s): float(np.mean([c[name(*s)] for c in cells])) for s in SETTINGS}
    best = max(SETTINGS[1:], key=lambda s: score[name(*s)])
    kept = score[name(*best)] >= score["off"] + MARGIN
    print("score (mean Joint + re-rank R@1 over the models and sizes): "
          + ", ".join(f"{n} {s:.2f}" for n, s in score.items()))  # fmt: skip
    print(f"best: {name(*best)}; kept by the rule: {kept}")
    ms: dict = {}
    if kept:  # condition 3's time, beside today's, at the largest size
        for run, full in fulls.items():
            largest = full.head("database", places + max(SIZES))
            ms[run] = {name(*s): ms_one_at_a_time(largest, setting(cfg, *s)) for s in
                       (SETTINGS[0], best)}  # fmt: skip
            print(f"  {run}: " + ", ".join(f"{n} {t:.1f} ms" for n, t in ms[run].items()))
    if args.out is not None:
        result = {"models": models, "score": score, "best": name(*best), "kept": kept, "ms": ms}
        write_json_atomic(args.out, result)


if __name__ == "__main__":
    main()
