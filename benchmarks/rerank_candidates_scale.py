"""The shortlist's length at scale (issue 22): `evaluation.rerank_candidates`, chosen again on
simulated radar only.

Joint + re-rank shift-searches the signature's first K places. This script applies the rule
written in docs/benchmarks.md before its results were seen: case A of `rerank_scan_context.py`
(the seq07 re-drive's simulated radar, the frames between those `scale_geometry.py` reports)
against the map-built database with 10,000 and 100,000 wrong places, for each model given,
scored by the default Joint + re-rank's R@1 within 3 m (the evaluation's own path, every
setting but K at its default) averaged over the models and both sizes. Each K is then timed one
query at a time at the largest size beside the default's. The real scans are never loaded.

    python benchmarks/rerank_candidates_scale.py --bench real_bench --cache geometry_places \\
        --towns 85 --checkpoint src/radar2lidar/pretrained/sim2real \\
        --checkpoint aug2_s1/sim2real --checkpoint sig40_s0/sim2real --out candidates.json
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from rerank_scan_context import case_a_sessions
from scale_geometry import add_study_arguments

from radar2lidar.allocator import keep_freed_memory
from radar2lidar.baselines.scan_context import column_spectra
from radar2lidar.config import EvaluationConfig, load_config
from radar2lidar.evaluation.knn import warm_index
from radar2lidar.evaluation.member_shortlist import member_shortlist
from radar2lidar.evaluation.metrics import recall_by_distance
from radar2lidar.evaluation.rerank import ScanContextTerm, embedding_spectra, rerank
from radar2lidar.io_utils import write_json_atomic
from radar2lidar.pipelines.descriptors import DescriptorBank, load_embedders
from radar2lidar.pipelines.evaluate import run_tasks

LENGTHS = (100, 150, 200, 250)  # today's, ..., the longest 10 ms a query can hold at 100,000
SIZES = (10_000, 100_000)
TIE = 1.0  # points of score within which the shorter shortlist wins
BUDGET_MS = 10.0  # the time a query at 100,000 places, one at a time


def recall(bank: DescriptorBank, cfg: EvaluationConfig) -> float:
    """R@1 % within the threshold of Joint + re-rank as `evaluate` runs it."""
    r = run_tasks(bank, cfg, methods=("joint_rerank",), with_pr=False)
    q, db = bank.sessions["query"], bank.sessions["database"]
    top1 = r["joint_rerank"]["R2L"].ranking[:, :1]
    d = cfg.distance_threshold
    return 100.0 * recall_by_distance(top1, q.poses, db.poses, (d,))[f"{d:g}"]


def ms_one_at_a_time(bank: DescriptorBank, cfg: EvaluationConfig) -> float:
    """Joint + re-rank's milliseconds a query, each query searched (and its shortlist rescaled,
    where `evaluation.density_neighbours` asks it) and re-ranked alone. What a map makes once is
    made beforehand: the signatures' index, the places' scales, and the spectra of their
    embeddings and polar images (`embedding_spectra`, `column_spectra`)."""
    q, db = bank.sessions["query"], bank.sessions["database"]
    db_sig, q_sig = bank.get("joint", "database", "lidar"), bank.get("joint", "query", "radar")
    members = bank.embedder("joint", "radar").members
    db_emb, q_emb = (bank.embeddings("joint", s, m) for s, m in [("database", "lidar"),
                                                                  ("query", "radar")])  # fmt: skip
    warm_index(db_sig, cfg)
    k, scales = cfg.rerank_length(), None
    if cfg.density_neighbours:
        scales = bank.place_scales("joint", "database", "lidar", cfg.density_neighbours)
    spectra, sc_spectra = embedding_spectra(db_emb), column_spectra(db.lidar_sc)
    w = cfg.rerank_scan_context_weight
    t0 = time.perf_counter()
    for i in range(len(q)):
        first = member_shortlist(db_sig, q_sig[i : i + 1], members, k, cfg, scales)
        term = ScanContextTerm(q.radar_sc[i : i + 1], db.lidar_sc, w, sc_spectra)
        rerank(first, q_emb[i : i + 1], db_emb, k, term, spectra)
    return 1000.0 * (time.perf_counter() - t0) / len(q)


def model_case(full: DescriptorBank, base: int, cfg: EvaluationConfig) -> dict:
    """{"recall": {size: {K: R@1 %}}, "ms": {K: ms a query at the largest size}}."""
    out: dict = {"recall": {}, "ms": {}}
    for size in SIZES:
        bank = full.head("database", base + size)
        out["recall"][str(size)] = {}
        for k in LENGTHS:
            hit = recall(bank, cfg.model_copy(update={"rerank_candidates": k}))
            out["recall"][str(size)][str(k)] = hit
            print(f"  {size:,} wrong places, {k} candidates: R@1 {hit:.1f} %")
    largest = full.head("database", base + max(SIZES))
    for k in LENGTHS:
        out["ms"][str(k)] = ms_one_at_a_time(
            largest, cfg.model_copy(update={"rerank_candidates": k})
        )
        print(f"  {k} candidates: {out['ms'][str(k)]:.1f} ms a query one at a time")
    return out


def choose(models: dict[str, dict]) -> tuple[int, dict[str, float]]:
    """The rule: the shortest length whose mean R@1 over the models and sizes is within TIE
    points of the best length's, then the next shorter one until every model's time fits the
    budget. Returns (the length, score by length)."""
    cells = [m["recall"][str(s)] for m in models.values() for s in SIZES]
    score = {str(k): float(np.mean([c[str(k)] for c in cells])) for k in LENGTHS}
    best = max(score.values())
    chosen = next(k for k in LENGTHS if score[str(k)] >= best - TIE)
    while chosen != LENGTHS[0] and any(m["ms"][str(chosen)] > BUDGET_MS for m in models.values()):
        chosen = LENGTHS[LENGTHS.index(chosen) - 1]
    return chosen, score


def case_a_setup(
    description: str, add_arguments: Callable[[argparse.ArgumentParser], None] | None = None
) -> tuple[argparse.Namespace, EvaluationConfig, dict, int]:
    """What the rule scripts on case A start with: their options (and a script's own, from
    `add_arguments`), the evaluation's defaults for R2L, and case A's sessions at the largest
    size with the number of the map's own places. The allocator's thresholds are the CLI's."""
    keep_freed_memory()
    ap = argparse.ArgumentParser(description=description)
    add_study_arguments(ap)
    ap.add_argument("--checkpoint", type=Path, action="append", required=True)
    ap.add_argument("--reported-queries", type=int, default=100, help="scale_geometry's")
    ap.add_argument("--out", type=Path, default=None)
    if add_arguments is not None:
        add_arguments(ap)
    args = ap.parse_args()
    cfg = load_config("cpu").evaluation.model_copy(update={"tasks": ("R2L",)})
    sessions, places = case_a_sessions(args, max(SIZES))
    return args, cfg, sessions, places


def main() -> None:
    args, cfg, sessions, places = case_a_setup(__doc__.split("\n\n")[0])
    models = {}
    for run in args.checkpoint:
        print(f"{run}: {len(sessions['query'])} seq07 frames")
        full = DescriptorBank(sessions, load_embedders({"joint": run}), print)
        models[str(run)] = model_case(full, places, cfg)
    chosen, score = choose(models)
    print("score (mean Joint + re-rank R@1 over the models and sizes): "
          + ", ".join(f"{k} {s:.2f}" for k, s in score.items()))  # fmt: skip
    print(f"chosen by the rule: {chosen} (the code's default: {cfg.rerank_length()})")
    if args.out is not None:
        write_json_atomic(args.out, {"models": models, "score": score, "chosen": chosen})


if __name__ == "__main__":
    main()
