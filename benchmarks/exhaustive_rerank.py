"""Joint + exhaustive re-rank: its coarse stage's settings, chosen on simulated radar, and its
speed at 100,000 places beside exhaustive Scan Context's, measured in the same run.

Part 1 (the choice) queries the simulated radar of a `benchmark real` run (its second drive)
against its database grown by wrong places and prints, for each frequency cut (all 40 rings
kept), then each number of ring components (at the chosen cut), then each number of candidates
shift-searched in full (at both), recall@1 and how often the top-1 is the full shift search's
over every frame. The rule, written before the 10,000-place
figures were read (a first look at 1,951 places of one town came before it): the smallest
setting whose top-1 agrees with the full search on at least 99 % of the simulated queries. Real
scans take no part in it.

Part 2 (the speed) times each method on the real scans, batched and one query at a time, on a
database of `--speed-places` places (`--speed-only`: this part alone, with the code's
settings). Rendering 100,000 distinct wrong places is out of reach on 2 cores, so that database
is the grown one repeated, each copy turned by its own yaw (a sector roll of images and
embeddings): the search does the work of that many places, but its recall there means nothing
and is not reported.

    python benchmarks/exhaustive_rerank.py --bench real_bench --distractors 10000
"""

from __future__ import annotations

import argparse
import functools
import resource
import time
from pathlib import Path

import numpy as np

from radar2lidar.config import EvaluationConfig, load_config
from radar2lidar.evaluation.ann import ann_search, build_index, plan_index
from radar2lidar.evaluation.exhaustive_rerank import (
    COARSE_COMPONENTS,
    COARSE_FREQUENCIES,
    coarse_index,
    exhaustive_rerank,
)
from radar2lidar.evaluation.metrics import recall_at_n
from radar2lidar.evaluation.rerank import ScanContextTerm, rerank
from radar2lidar.evaluation.retrieval import Retrieval, retrieve_scan_context
from radar2lidar.evaluation.transfer import correlation_distances
from radar2lidar.inference.pretrained import joint_run
from radar2lidar.pipelines.descriptors import load_embedders
from radar2lidar.pipelines.distractors import default_sources, distractor_pool, with_distractors
from radar2lidar.pipelines.map_drives import in_map_frame
from radar2lidar.pipelines.real_radar_scale import evenly_spaced
from radar2lidar.pipelines.stages import StageTimer
from radar2lidar.preprocessing.store import load_prepared

AGREEMENT = 0.99  # the rule: the smallest setting whose top-1 is the full search's this often


def ints(text: str) -> list[int]:
    return [int(part) for part in text.split(",")]


def choose(full, q_emb, q_poses, db_emb, db_poses, settings, distance, name, default) -> int:
    """The first of `settings` ({value: (coarse_index keywords, candidates)}) whose top-1 agrees
    with the full shift search over every frame (`full`) on at least AGREEMENT of the queries."""
    hit = recall_at_n(full[:, None], q_poses, db_poses, distance, 1)["recall@1"]
    print(f"full shift search over every frame: R@1 {100 * hit:.1f} % ({len(q_emb)} queries)")
    chosen = None
    for value, (keywords, candidates) in settings.items():
        index = coarse_index(db_emb, **keywords)
        t0 = time.perf_counter()
        r = exhaustive_rerank(q_emb, db_emb, 1, candidates=candidates, index=index)
        ms = 1000 * (time.perf_counter() - t0) / len(q_emb)
        agree = float(np.mean(r.ranking[:, 0] == full))
        hit = recall_at_n(r.ranking[:, :1], q_poses, db_poses, distance, 1)["recall@1"]
        print(f"{name} {value:2d}: R@1 {100 * hit:5.1f} %, top-1 = full search's "
              f"{100 * agree:5.1f} %, {ms:6.1f} ms / query (batched), "
              f"{index.spectra[:, :, 0].nbytes} bytes a place")  # fmt: skip
        if chosen is None and agree >= AGREEMENT:
            chosen = value
    print(f"chosen by the rule: {chosen} (the code's default: {default})")
    return chosen or max(settings)


def turned_copies(x: np.ndarray, copies: int, places: int) -> np.ndarray:
    """`places` rows: `x` repeated, copy k rolled by k * 7 sectors."""
    reps = [np.roll(x, 7 * k, axis=2) for k in range(copies)]
    return np.concatenate(reps)[:places]


def timed(label: str, fn, queries: int, single: list) -> float:
    t0 = time.perf_counter()
    fn(slice(None))
    batched = 1000 * (time.perf_counter() - t0) / queries
    t0 = time.perf_counter()
    for i in single:
        fn(slice(i, i + 1))
    one = 1000 * (time.perf_counter() - t0) / len(single)
    print(f"{label:50s} {batched:9.1f} ms / query batched, {one:9.1f} one at a time")
    return one


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bench", type=Path, required=True, help="a `benchmark real` output")
    ap.add_argument("--maps", type=Path, default=Path("../shared/real/maps"))
    ap.add_argument("--distractors", type=int, default=10000)
    ap.add_argument("--checkpoint", type=Path, default=None, help="default: the shipped model")
    ap.add_argument("--cuts", default="4,8,12,16,24,32")
    ap.add_argument("--components", default="4,8,12,16,24,40", help="ring components kept")
    ap.add_argument("--candidates", default="10,25,50,100", help="shift-searched in full")
    ap.add_argument("--simulated-queries", type=int, default=200)
    ap.add_argument("--speed-places", type=int, default=100_000)
    ap.add_argument("--speed-only", action="store_true", help="part 2 with the code's settings")
    ap.add_argument(
        "--scan-context-weight", type=float, default=None,
        help="also time both re-rankings with Scan Context's term at this weight (default: "
        "evaluation.rerank_scan_context_weight, when it is set)",
    )  # fmt: skip
    args = ap.parse_args()
    cfg = load_config("cpu", None, ["simulation.stride=2"])
    weight = args.scan_context_weight
    weight = cfg.evaluation.rerank_scan_context_weight if weight is None else weight
    pool = distractor_pool(
        default_sources(args.maps), args.bench / "distractors", cfg, StageTimer(0, print), False
    )
    db = with_distractors(
        load_prepared(args.bench / "prepared/session_00_map_frame.npz"), pool, args.distractors
    )
    sim = evenly_spaced(
        load_prepared(
            in_map_frame(args.bench / "prepared/session_01.npz", args.bench / "simulation")
        ),
        args.simulated_queries,
    )
    real = load_prepared(args.bench / "real_queries.npz")
    emb = load_embedders({"joint": joint_run(args.checkpoint)})["joint"]
    db_emb, db_sig = emb.embeddings_and_signatures(db.lidar_images(), "lidar")
    if not args.speed_only:
        print(f"part 1: {len(sim)} simulated radar queries, {len(db):,} places")
    cut, components = COARSE_FREQUENCIES, COARSE_COMPONENTS
    k = cfg.evaluation.exhaustive_candidates
    if not args.speed_only:
        sim_emb, d = emb.embeddings(sim.radar_images(), "radar"), cfg.evaluation.distance_threshold
        full = correlation_distances(sim_emb, db_emb).argmin(axis=1)
        pick = functools.partial(choose, full, sim_emb, sim.poses, db_emb, db.poses, distance=d)
        cuts = {c: ({"frequencies": c, "components": 40}, 100) for c in ints(args.cuts)}
        cut = pick(cuts, name="cut", default=cut)
        kept = {c: ({"frequencies": cut, "components": c}, 100) for c in ints(args.components)}
        components = pick(kept, name="components", default=components)
        shortlists = {n: ({"frequencies": cut, "components": components}, n)
                      for n in ints(args.candidates)}  # fmt: skip
        k = pick(shortlists, name="candidates", default=k)

    copies = -(-args.speed_places // len(db))
    big_emb = turned_copies(db_emb, copies, args.speed_places)
    big_sc = turned_copies(db.lidar_sc, copies, args.speed_places)
    big_sig = np.concatenate([db_sig] * copies)[: args.speed_places]  # rotation invariant
    t0 = time.perf_counter()
    index_big = coarse_index(big_emb, cut, components)
    print(f"coarse index of {len(big_emb):,} places built in {time.perf_counter() - t0:.1f} s")
    q_emb, q_sig = emb.embeddings_and_signatures(real.radar_images(), "radar")
    ev = EvaluationConfig(tasks=("R2L",))
    single = list(range(len(real)))
    plan = plan_index(*big_sig.shape)  # as `evaluate` chooses it, built once outside timing
    index = build_index(big_sig, plan)  # None: exact search
    print(f"part 2: {len(real)} real scans, {args.speed_places:,} places, coarse cut {cut}, "
          f"{components} components, {k} candidates, signature index {plan.kind}")  # fmt: skip

    def signature(s, k=ev.max_n):
        dist, idx = ann_search(big_sig, index, plan, q_sig[s], k)
        return Retrieval(idx, dist)

    def term(s, w):
        return ScanContextTerm(real.radar_sc[s], big_sc, w) if w > 0 else None

    def reranked(s, w=0.0):
        first = signature(s, ev.rerank_length())
        return rerank(first, q_emb[s], big_emb, ev.rerank_length(), term(s, w))

    def exhaustive(s, w=0.0):
        return exhaustive_rerank(
            q_emb[s], big_emb, ev.max_n, candidates=k, index=index_big, scan_context=term(s, w)
        )

    def scan_context(s):
        return retrieve_scan_context(real.radar_sc[s], big_sc, ev, with_pr=False, exhaustive=True)

    methods = [("Joint (signature)", signature), ("Joint + re-rank", reranked),
               ("Joint + exhaustive re-rank", exhaustive)]  # fmt: skip
    if weight > 0:
        methods += [(f"{name}, Scan Context w {weight:g}", functools.partial(fn, w=weight))
                    for name, fn in methods[1:]]  # fmt: skip
    for label, fn in [*methods, ("Scan Context (exhaustive)", scan_context)]:
        timed(label, fn, len(real), single)
    mb = {"embeddings": big_emb.nbytes, "coarse index": index_big.nbytes, "scan contexts":
          big_sc.nbytes, "signatures": big_sig.nbytes}  # fmt: skip
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(", ".join(f"{k} {v / 1e6:.0f} MB" for k, v in mb.items()), f"; peak RSS {rss:.0f} MB")


if __name__ == "__main__":
    main()
