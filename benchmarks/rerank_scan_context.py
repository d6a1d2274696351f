"""Scan Context inside the re-rank (issue 22): its weight w, chosen on simulated radar only.

Both re-rankings order their shortlist by `d_embedding + w * d_scan_context`
(`evaluation.rerank_scan_context_weight`). This script applies the rule written in
docs/benchmarks.md before any result was seen, on query sets no reported figure uses:
- A: the seq07 re-drive's simulated radar, the frames halfway between those that
  `scale_geometry.py` reports, against its map-built database with 10,000 and 100,000 wrong places;
- B: the demo's training halves (session_01_train against session_00_train; the shipped model
  never trained on the demo's town) against 10,000 of the simulator's wrong places.
Each shortlist does not depend on w, so it is searched once and every w re-orders it. The real
scans are never loaded.

    python benchmarks/rerank_scan_context.py --bench real_bench --cache geometry_places \\
        --towns 85 --simulator-cache real_bench/distractors --demo demo_out/splits \\
        --out rerank_scan_context.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scale_geometry import add_study_arguments, study_places

from radar2lidar.config import load_config
from radar2lidar.evaluation.metrics import recall_by_distance
from radar2lidar.evaluation.rerank import ScanContextTerm, shift_search
from radar2lidar.inference.pretrained import joint_run
from radar2lidar.io_utils import write_json_atomic
from radar2lidar.pipelines.descriptors import DescriptorBank, load_embedders
from radar2lidar.pipelines.distractors import default_sources, distractor_pool, with_distractors
from radar2lidar.pipelines.evaluate import run_tasks
from radar2lidar.pipelines.stages import StageTimer
from radar2lidar.preprocessing.store import PreparedSequence, load_prepared
from radar2lidar.vocabulary import METHODS, RERANK_METHODS

WEIGHTS = (0.0, 0.125, 0.25, 0.5, 1.0, 2.0)
MAX_LOSS = 1.0  # points below w = 0 that no case and no re-ranking may lose
TIE = 0.5  # points of score a larger w must gain over a smaller one


def between_reported(seq: PreparedSequence, reported: int) -> PreparedSequence:
    """The frames halfway between the `reported` evenly spaced ones (`evenly_spaced`)."""
    shown = np.linspace(0, len(seq) - 1, reported).round().astype(np.int64)
    half = np.unique(((shown[:-1] + shown[1:]) / 2).round().astype(np.int64))
    return seq.select(np.setdiff1d(half, shown), f"{seq.name}_between")


def case_a_sessions(
    args: argparse.Namespace, wrong: int
) -> tuple[dict[str, PreparedSequence], int]:
    """Case A's sessions, from `add_study_arguments`' options and `--reported-queries`: the
    map-built database grown by `wrong` wrong places, and the seq07 frames between the reported
    ones; with the number of the map's own places, which lead the database."""
    database, simulated, pool, _, _ = study_places(
        args.bench, args.map, args.maps, args.cache, args.towns, wrong
    )
    sessions = {
        "database": with_distractors(database, pool, wrong),
        "query": between_reported(simulated, args.reported_queries),
    }
    return sessions, len(database)


def case_recalls(
    bank: DescriptorBank, distance: float, weights=WEIGHTS
) -> dict[str, dict[str, float]]:
    """{method: {w: R@1 % within `distance`}} for both re-rankings, R2L, "query" against
    "database", and a check that the evaluation's own path gives the same top-1 at w = 1."""
    # w = 0: the shortlists alone (they do not depend on w), without the default's term
    base = load_config("cpu").evaluation.model_copy(
        update={"tasks": ("R2L",), "rerank_scan_context_weight": 0.0}
    )
    q, db = bank.sessions["query"], bank.sessions["database"]
    q_emb = bank.embeddings("joint", "query", "radar")
    db_emb = bank.embeddings("joint", "database", "lidar")
    term = ScanContextTerm(q.radar_sc, db.lidar_sc, 1.0)
    out = {}
    for method in RERANK_METHODS:
        k = base.rerank_length() if method == "joint_rerank" else base.exhaustive_candidates
        shortlist = run_tasks(bank, base, methods=(method,), with_pr=False)[method]["R2L"]
        cand = shortlist.ranking[:, :k]
        emb, _ = shift_search(q_emb, db_emb, cand)
        sc = term.distances(cand)
        recalls = {}
        for w in weights:
            top1 = np.take_along_axis(cand, np.argmin(emb + w * sc, axis=1)[:, None], 1)
            r1 = recall_by_distance(top1, q.poses, db.poses, (distance,))[f"{distance:g}"]
            recalls[f"{w:g}"] = 100.0 * r1
        weighted = base.model_copy(update={"rerank_scan_context_weight": 1.0})
        own = run_tasks(bank, weighted, methods=(method,), with_pr=False)[method]["R2L"]
        mine = np.take_along_axis(cand, np.argmin(emb + sc, axis=1)[:, None], 1)[:, 0]
        agree = float(np.mean(own.ranking[:, 0] == mine))
        print(f"  {METHODS[method]}: " + ", ".join(f"w {w} {r:.1f}" for w, r in recalls.items())
              + f" (evaluation's own top-1 at w = 1 agrees on {100 * agree:.1f} %)")  # fmt: skip
        out[method] = recalls
    return out


def choose(cases: dict[str, dict[str, dict[str, float]]]) -> tuple[float, dict[str, float]]:
    """The rule: the best mean R@1 among the w that lose at most MAX_LOSS anywhere against
    w = 0, a larger w winning only by more than TIE points. Returns (w, score by w)."""
    cells = [per_w for per_method in cases.values() for per_w in per_method.values()]
    score = {w: float(np.mean([c[f"{w:g}"] for c in cells])) for w in WEIGHTS}
    chosen = 0.0
    for w in WEIGHTS:
        safe = all(c[f"{w:g}"] >= c["0"] - MAX_LOSS for c in cells)
        if safe and score[w] > score[chosen] + TIE:
            chosen = w
    return chosen, score


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_study_arguments(ap)
    ap.add_argument("--simulator-cache", type=Path, required=True, help="`benchmark real`'s")
    ap.add_argument("--demo", type=Path, required=True, help="a demo's splits folder")
    ap.add_argument("--reported-queries", type=int, default=100, help="scale_geometry's")
    ap.add_argument("--checkpoint", type=Path, default=None, help="default: the shipped model")
    ap.add_argument("--distractors", default="10000,100000", help="case A's wrong places")
    ap.add_argument("--demo-distractors", type=int, default=10_000, help="case B's")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    counts = [int(n) for n in args.distractors.split(",")]
    embedders = load_embedders({"joint": joint_run(args.checkpoint)})
    distance = load_config("cpu").evaluation.distance_threshold
    cases = {}

    sessions, places = case_a_sessions(args, max(counts))
    full = DescriptorBank(sessions, embedders, print)
    for n in counts:
        name = f"A: {len(sessions['query'])} seq07 frames, map-built, {n:,} wrong places"
        print(name)
        cases[name] = case_recalls(full.head("database", places + n), distance)

    cfg = load_config("cpu", None, ["simulation.stride=2"])
    sources = default_sources(args.maps)
    timer = StageTimer(2 * len(sources), print)
    simulator_pool = distractor_pool(sources, args.simulator_cache, cfg, timer, False)
    demo_db = with_distractors(
        load_prepared(args.demo / "session_00_train.npz"), simulator_pool, args.demo_distractors
    )
    demo_q = load_prepared(args.demo / "session_01_train.npz")
    name = f"B: {len(demo_q)} demo queries (training halves), simulator's render, "
    name += f"{args.demo_distractors:,} wrong places"
    print(name)
    bank = DescriptorBank({"database": demo_db, "query": demo_q}, embedders, print)
    cases[name] = case_recalls(bank, distance)

    chosen, score = choose(cases)
    print("score (mean R@1 of both re-rankings over the cases): "
          + ", ".join(f"w {w:g} {s:.2f}" for w, s in score.items()))  # fmt: skip
    print(f"chosen by the rule: w = {chosen:g}")
    if args.out is not None:
        result = {"cases": cases, "score": {f"{w:g}": s for w, s in score.items()}}
        write_json_atomic(args.out, result | {"chosen": chosen})


if __name__ == "__main__":
    main()
