"""The share of IVF cells the signature index probes (issue 22), chosen on simulated radar only.

Above `ann.FLAT_MAX_PLACES` the signatures are searched through IVF-PQ, and a cross-modal query
can lie far from its place, in a cell the search does not visit. This script applies the rule
written in docs/benchmarks.md before its results were seen: case A of
`rerank_scan_context.py` (the seq07 re-drive's simulated radar, the frames between the reported
ones) against the map-built database with 100,000 wrong places, for each model given, scored by
the default Joint + re-rank's R@1 averaged over the models. The index is built once per model;
only the probes change between fractions. The exact search is printed beside them. The real
scans are never loaded.

    python benchmarks/index_probes.py --bench real_bench --cache geometry_places --towns 85 \\
        --checkpoint src/radar2lidar/pretrained/sim2real --checkpoint ship_s2/sim2real \\
        --out index_probes.json
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
from rerank_scan_context import case_a_sessions
from scale_geometry import add_study_arguments

from radar2lidar.config import load_config
from radar2lidar.evaluation.ann import PROBE_DIVISOR, ann_search, build_index, plan_index
from radar2lidar.evaluation.knn import knn
from radar2lidar.evaluation.metrics import recall_by_distance
from radar2lidar.evaluation.rerank import ScanContextTerm, rerank_distances
from radar2lidar.evaluation.scale import SHORTLIST, scale_metrics
from radar2lidar.io_utils import write_json_atomic
from radar2lidar.pipelines.descriptors import DescriptorBank, load_embedders

DIVISORS = (8, 4, 2, 1)  # one cell in 8 (the default before this rule), ..., every cell
TIE = 1.0  # points of score within which the smaller fraction wins


def joint_rerank_recall(bank: DescriptorBank, candidates: np.ndarray, cfg) -> float:
    """R@1 % of the default Joint + re-rank over these signature `candidates` [Q, K]."""
    q, db = bank.sessions["query"], bank.sessions["database"]
    term = ScanContextTerm(q.radar_sc, db.lidar_sc, cfg.rerank_scan_context_weight)
    dist, _ = rerank_distances(
        bank.embeddings("joint", "query", "radar"),
        bank.embeddings("joint", "database", "lidar"),
        candidates,
        term,
    )
    top1 = np.take_along_axis(candidates, np.argmin(dist, axis=1)[:, None], 1)
    d = cfg.distance_threshold
    return 100.0 * recall_by_distance(top1, q.poses, db.poses, (d,))[f"{d:g}"]


def model_case(bank: DescriptorBank, cfg) -> dict[str, dict[str, float]]:
    """{"exact" or "1/d": {"joint_rerank": R@1 %, "in_first_100": %}} for one model."""
    q, db = bank.sessions["query"], bank.sessions["database"]
    signatures = bank.get("joint", "database", "lidar")
    queries = bank.get("joint", "query", "radar")
    k = cfg.rerank_length()

    def row(candidates: np.ndarray) -> dict[str, float]:
        metrics = scale_metrics(candidates, q.poses, db.poses, (), cfg.distance_threshold)
        share = 100.0 * metrics[f"share_in_first_{SHORTLIST}"]
        return {"joint_rerank": joint_rerank_recall(bank, candidates, cfg), "in_first_100": share}

    out = {"exact": row(knn(signatures, queries, k, index="flat")[1])}
    plan = plan_index(*signatures.shape)
    index = build_index(signatures, plan)
    for divisor in DIVISORS:
        probes = dataclasses.replace(plan, nprobe=max(1, plan.nlist // divisor))
        out[f"1/{divisor}"] = row(ann_search(signatures, index, probes, queries, k)[1])
        print(f"  {probes.nprobe} of {plan.nlist} cells: {out[f'1/{divisor}']}")
    print(f"  exact: {out['exact']}")
    return out


def choose(models: dict[str, dict[str, dict[str, float]]]) -> tuple[int, dict[str, float]]:
    """The rule: the smallest fraction whose mean Joint + re-rank R@1 over the models is within
    TIE points of the best fraction's. Returns (its divisor, score by fraction)."""
    score = {
        f"1/{d}": float(np.mean([m[f"1/{d}"]["joint_rerank"] for m in models.values()]))
        for d in DIVISORS
    }
    best = max(score.values())
    return next(d for d in DIVISORS if score[f"1/{d}"] >= best - TIE), score


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_study_arguments(ap)
    ap.add_argument("--checkpoint", type=Path, action="append", required=True)
    ap.add_argument("--distractors", type=int, default=100_000)
    ap.add_argument("--reported-queries", type=int, default=100, help="scale_geometry's")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    cfg = load_config("cpu").evaluation
    sessions, _ = case_a_sessions(args, args.distractors)
    models = {}
    for run in args.checkpoint:
        print(f"{run}: {len(sessions['query'])} seq07 frames, {args.distractors:,} wrong places")
        bank = DescriptorBank(sessions, load_embedders({"joint": run}), print)
        models[str(run)] = model_case(bank, cfg)
    chosen, score = choose(models)
    print("score (mean Joint + re-rank R@1 over the models): "
          + ", ".join(f"{f} {s:.2f}" for f, s in score.items()))  # fmt: skip
    print(f"chosen by the rule: one cell in {chosen} (the code's default: {PROBE_DIVISOR})")
    if args.out is not None:
        write_json_atomic(args.out, {"models": models, "score": score, "chosen": chosen})


if __name__ == "__main__":
    main()
