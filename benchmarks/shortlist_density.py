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

`--time-only K,A --passes 3` skips the selection and times setting (K, A) beside k = 0 only, the
passes interleaved, each model's figure the median of its passes; it first checks that the
cached row norms change no bit of the signatures' search, and the map's spectra made once no bit
of Joint + re-rank, on each model's own descriptors.
"""

from __future__ import annotations

import itertools
import time

import numpy as np
from rerank_candidates_scale import SIZES, case_a_setup, ms_one_at_a_time, recall

from radar2lidar.baselines.scan_context import column_spectra
from radar2lidar.config import EvaluationConfig
from radar2lidar.evaluation.ann import ann_search, plan_index
from radar2lidar.evaluation.density import signature_shortlist
from radar2lidar.evaluation.knn import auto_index
from radar2lidar.evaluation.rerank import ScanContextTerm, embedding_spectra, rerank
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


def norms_change_nothing(bank: DescriptorBank, cfg: EvaluationConfig) -> bool:
    """Whether the signatures' search of every query for the rescaled pool is the same to the
    bit with the cached row norms as without them, on this model's own signatures."""
    db, q = bank.get("joint", "database", "lidar"), bank.get("joint", "query", "radar")
    plan = plan_index(*db.shape)
    index, norms = auto_index(db, plan)
    plain = ann_search(db, index, plan, q, cfg.density_pool)
    cached = ann_search(db, index, plan, q, cfg.density_pool, norms)
    return all(np.array_equal(a, b) for a, b in zip(plain, cached, strict=True))


def spectra_change_nothing(bank: DescriptorBank, cfg: EvaluationConfig) -> bool:
    """Whether Joint + re-rank ranks and scores every query the same to the bit with the map's
    spectra made once (as `ms_one_at_a_time` times it) as with its candidates' made per query."""
    q, db = bank.sessions["query"], bank.sessions["database"]
    db_emb, q_emb = (
        bank.embeddings("joint", "database", "lidar"),
        bank.embeddings("joint", "query", "radar"),
    )
    k, w = cfg.rerank_length(), cfg.rerank_scan_context_weight
    first = signature_shortlist(
        bank.get("joint", "database", "lidar"), bank.get("joint", "query", "radar"), k, cfg
    )
    plain = rerank(first, q_emb, db_emb, k, ScanContextTerm(q.radar_sc, db.lidar_sc, w))
    term = ScanContextTerm(q.radar_sc, db.lidar_sc, w, column_spectra(db.lidar_sc))
    made = rerank(first, q_emb, db_emb, k, term, embedding_spectra(db_emb))
    return all(
        np.array_equal(getattr(plain, f), getattr(made, f)) for f in ("ranking", "distances", "yaw")
    )


def timed(bank: DescriptorBank, cfg: EvaluationConfig, best: tuple, passes: int) -> dict:
    """{setting: [ms a query one at a time, a pass each]} for k = 0 and `best`, interleaved."""
    out: dict = {name(*s): [] for s in (SETTINGS[0], best)}
    for _ in range(passes):
        for s in (SETTINGS[0], best):
            out[name(*s)].append(ms_one_at_a_time(bank, setting(cfg, *s)))
    return out


def time_only(args, cfg: EvaluationConfig, sessions: dict, places: int) -> None:
    """Condition 3 alone: (K, A) beside k = 0 among the largest size, the median of the passes."""
    k, a = args.time_only.split(",")
    best, result = (int(k), float(a)), {}
    for run in args.checkpoint:
        print(f"{run}: {len(sessions['query'])} seq07 frames")
        full = DescriptorBank(sessions, load_embedders({"joint": run}), print)
        largest = full.head("database", places + max(SIZES))
        same = norms_change_nothing(largest, cfg)
        spectra_same = spectra_change_nothing(largest, cfg)
        passes = timed(largest, cfg, best, args.passes)
        median = {n: float(np.median(t)) for n, t in passes.items()}
        result[str(run)] = {"norms_change_nothing": same, "spectra_change_nothing": spectra_same,
                            "passes": passes, "median": median}  # fmt: skip
        each = "; ".join(f"{n} " + " ".join(f"{x:.1f}" for x in t) for n, t in passes.items())
        middle = ", ".join(f"{n} {t:.1f} ms" for n, t in median.items())
        print(f"  the row norms change no bit: {same}; the map's spectra: {spectra_same}; "
              f"median {middle}; passes {each}")  # fmt: skip
    if args.out is not None:
        write_json_atomic(args.out, {"time_only": args.time_only, "models": result})


def add_arguments(ap) -> None:
    ap.add_argument("--time-only", metavar="K,A", default=None,
                    help="no selection: time setting (K, A) beside k = 0 only")  # fmt: skip
    ap.add_argument("--passes", type=int, default=1, help="timing passes with --time-only")


def main() -> None:
    args, cfg, sessions, places = case_a_setup(__doc__.split("\n\n")[0], add_arguments)
    if args.time_only is not None:
        return time_only(args, cfg, sessions, places)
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
