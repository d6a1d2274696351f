"""An ensemble's Joint + re-rank among 100,000 map-built places: the joined signature's
shortlist against the members' order of its pool (`evaluation.member_shortlist`), timed in
alternation in one process, with Joint's signature search as the reference.

The database is `scale_geometry.py`'s (the map's 750 places and the map-built wrong places);
the queries are its simulated re-drive. Both shortlists are rescaled by their own signatures'
place scales and re-ranked at the model's own length, each query set batched, as the scale
study times them; what a map builds once (indexes, scales) is built before any timing.

    python benchmarks/member_shortlist.py --bench RB --cache geometry_places --towns 85 \\
        --out member_shortlist.json
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from scale_geometry import add_study_arguments, study_places

from radar2lidar.allocator import keep_freed_memory
from radar2lidar.config import EvaluationConfig, load_config
from radar2lidar.evaluation.density import place_scales, signature_shortlist
from radar2lidar.evaluation.knn import warm_index
from radar2lidar.evaluation.member_shortlist import member_shortlist
from radar2lidar.evaluation.metrics import recall_by_distance
from radar2lidar.evaluation.rerank import ScanContextTerm, rerank
from radar2lidar.evaluation.retrieval import ranking_length
from radar2lidar.inference.pretrained import joint_run
from radar2lidar.io_utils import write_json_atomic
from radar2lidar.pipelines.descriptors import DescriptorBank, load_embedders, model_settings
from radar2lidar.pipelines.distractors import with_distractors
from radar2lidar.pipelines.evaluate import run_tasks
from radar2lidar.pipelines.real_radar_scale import evenly_spaced


def main() -> None:
    keep_freed_memory()  # as the CLI does
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_study_arguments(ap)
    ap.add_argument("--distractors", type=int, default=100_000)
    ap.add_argument("--simulated-queries", type=int, default=100)
    ap.add_argument("--passes", type=int, default=5, help="timed passes of each, alternating")
    ap.add_argument("--checkpoint", type=Path, default=None, help="default: the shipped model")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    places, simulated, pool, _, _ = study_places(
        args.bench, args.map, args.maps, args.cache, args.towns, args.distractors
    )
    database = with_distractors(places, pool, args.distractors)
    queries = evenly_spaced(simulated, args.simulated_queries)
    cfg = load_config("cpu", None, []).evaluation.model_copy(update={"tasks": ("R2L",)})
    embedders = load_embedders({"joint": joint_run(args.checkpoint)}, database.radar_sc.shape[1:])
    bank = DescriptorBank({"database": database, "query": queries}, embedders, print)
    run = Shortlists(bank, cfg)
    print(f"{run.members} members, {len(database):,} places, {len(queries)} queries")
    got = run_tasks(bank, cfg, query_session="query", methods=("joint_rerank",), with_pr=False)
    same = np.array_equal(got["joint_rerank"]["R2L"].ranking, run.reranked(joined=False).ranking)
    times: dict[str, list[float]] = {"joint": [], "joined": [], "members": []}
    for _ in range(args.passes):
        for name in times:
            t0 = time.perf_counter()
            run.signature() if name == "joint" else run.reranked(joined=name == "joined")
            times[name].append(1000.0 * (time.perf_counter() - t0) / len(queries))
    ms = {name: float(np.median(t)) for name, t in times.items()}
    recall = {
        name: run.recall(run.reranked(joined=name == "joined")) for name in ("joined", "members")
    }
    result = {
        "places": len(database),
        "queries": len(queries),
        "members": run.members,
        "rerank_candidates": run.length,
        "ms_per_query": times,
        "median_ms_per_query": ms,
        "members_over_joined": ms["members"] / ms["joined"],
        "recall@1_3m": recall,
        "members_path_is_the_products": same,
    }
    for name, t in times.items():
        print(f"{name:8s} median {ms[name]:.1f} ms a query (passes {np.round(t, 1).tolist()})")
    print(f"members / joined: {result['members_over_joined']:.2f}; R@1 3 m {recall}")
    print(f"the members' path is the product's: {same}")
    if args.out is not None:
        write_json_atomic(args.out, result)


class Shortlists:
    """Joint + re-rank of one bank, its shortlist from the joined signature or the members'."""

    def __init__(self, bank: DescriptorBank, cfg: EvaluationConfig):
        self.bank, self.cfg = bank, cfg
        embedder = bank.embedder("joint", "radar")
        self.members = embedder.members
        self.length = cfg.rerank_length(model_settings(embedder))
        db, q = bank.sessions["database"], bank.sessions["query"]
        self.k = max(ranking_length(len(db), cfg), self.length)
        sig = {s: bank.get("joint", s, m) for s, m in (("database", "lidar"), ("query", "radar"))}
        self.joined = (sig["database"], sig["query"])
        warm_index(self.joined[0], cfg)
        k = cfg.density_neighbours
        self.joined_scales = place_scales(self.joined[0], db.poses, k)
        self.member_scales = bank.place_scales("joint", "database", "lidar", k)
        self.embeddings = (
            bank.embeddings("joint", "query", "radar"),
            bank.embeddings("joint", "database", "lidar"),
        )
        self.term = ScanContextTerm(q.radar_sc, db.lidar_sc, cfg.rerank_scan_context_weight)

    def signature(self):
        return signature_shortlist(*self.joined, self.k, self.cfg)

    def reranked(self, joined: bool):
        if joined:
            first = signature_shortlist(*self.joined, self.k, self.cfg, self.joined_scales)
        else:
            first = member_shortlist(
                *self.joined, self.members, self.k, self.cfg, self.member_scales
            )
        return rerank(first, *self.embeddings, self.length, self.term)

    def recall(self, retrieval) -> float:
        db, q = self.bank.sessions["database"], self.bank.sessions["query"]
        hits = recall_by_distance(retrieval.ranking, q.poses, db.poses, (3.0,))
        return float(hits["3"])


if __name__ == "__main__":
    main()
