"""The re-ranked distance scaled by each place's neighbourhood too (issue 22):
`evaluation.rerank_density_exponent`, chosen on simulated radar only.

The shortlist is already ordered by signature distance over scale ** 0.5 (`evaluation.density`).
This script applies the rule written in docs/benchmarks.md before its results were seen: case A
of `rerank_scan_context.py` (the seq07 re-drive's simulated frames between those
`scale_geometry.py` reports) against the map-built database with 10,000 and 100,000 wrong
places, for each model given, scored by Joint + re-rank's R@1 within 3 m (the evaluation's own
path, every other setting at its default) averaged over the models and both sizes. The best
exponent is kept if it beats 0 (today's) by at least a point. The real scans are never loaded.

    python benchmarks/rerank_density.py --bench real_bench --cache geometry_places \\
        --towns 85 --checkpoint src/radar2lidar/pretrained/sim2real \\
        --checkpoint aug2_s1/sim2real --checkpoint sig40_s0/sim2real --out rerank_density.json
"""

from __future__ import annotations

import numpy as np
from rerank_candidates_scale import SIZES, case_a_setup, recall

from radar2lidar.io_utils import write_json_atomic
from radar2lidar.pipelines.descriptors import DescriptorBank, load_embedders

EXPONENTS = (0.0, 0.25, 0.5, 1.0)  # 0: today's
MARGIN = 1.0  # points of score the best exponent must gain over 0 to be kept


def main() -> None:
    args, cfg, sessions, places = case_a_setup(__doc__.split("\n\n")[0])
    models: dict = {}
    for run in args.checkpoint:
        print(f"{run}: {len(sessions['query'])} seq07 frames")
        full = DescriptorBank(sessions, load_embedders({"joint": run}), print)
        models[str(run)] = {}
        for size in SIZES:
            bank = full.head("database", places + size)
            models[str(run)][str(size)] = {}
            for b in EXPONENTS:
                hit = recall(bank, cfg.model_copy(update={"rerank_density_exponent": b}))
                models[str(run)][str(size)][f"{b:g}"] = hit
                print(f"  {size:,} wrong places, exponent {b:g}: R@1 {hit:.1f} %")
    cells = [by_size for m in models.values() for by_size in m.values()]
    score = {f"{b:g}": float(np.mean([c[f"{b:g}"] for c in cells])) for b in EXPONENTS}
    best = max(EXPONENTS[1:], key=lambda b: score[f"{b:g}"])
    kept = score[f"{best:g}"] >= score["0"] + MARGIN
    print("score (mean Joint + re-rank R@1 over the models and sizes): "
          + ", ".join(f"{b} {s:.2f}" for b, s in score.items()))  # fmt: skip
    print(f"best: {best:g}; kept by the rule: {kept}")
    if args.out is not None:
        write_json_atomic(args.out, {"models": models, "score": score, "best": best, "kept": kept})


if __name__ == "__main__":
    main()
