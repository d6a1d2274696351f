"""`benchmark real --distractors N ...`: the real scans, and simulated radar of another drive of
the same stretch, against the map's database grown by N wrong places.

The simulated column asks the same question of radar the simulator made, so the two stand side
by side: a method that holds on simulated radar and falls on real radar is losing to the transfer
from simulation, not to scale. Every method's database descriptors are computed once, for the
largest N, before anything is timed (a map's are built offline), and so are each N's indexes
and scales (`build_offline`); each smaller N is the first rows of that database. Ranks are
read from the full ranking, so the worst rank is exact.
"""

from __future__ import annotations

import resource
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from radar2lidar.config import EvaluationConfig
from radar2lidar.evaluation.knn import warm_index
from radar2lidar.evaluation.scale import scale_metrics
from radar2lidar.evaluation.transfer import bank_transfer
from radar2lidar.pipelines.descriptors import DescriptorBank, load_embedders
from radar2lidar.pipelines.distractors import with_distractors
from radar2lidar.pipelines.evaluate import run_tasks
from radar2lidar.pipelines.report import markdown_table
from radar2lidar.preprocessing.store import PreparedSequence
from radar2lidar.vocabulary import METHODS, RERANK_METHODS

QUERY_SETS = {"real": "real radar", "simulated": "simulated radar"}


def evenly_spaced(seq: PreparedSequence, n: int) -> PreparedSequence:
    """At most `n` frames of `seq`, evenly spaced along it."""
    if len(seq) <= n:
        return seq
    return seq.select(np.linspace(0, len(seq) - 1, n).round().astype(np.int64), seq.name)


def database_megabytes(bank: DescriptorBank, method: str) -> float:
    """What `method` keeps per database in memory to search it: scan contexts, signatures, and
    the embeddings (and their coarse index) that the re-ranking methods shift-search."""
    parts = [bank.get(method, "database", "lidar")]
    if method in RERANK_METHODS:
        parts.append(bank.embeddings(method, "database", "lidar"))
    if method == "joint_exhaustive":
        parts = parts[1:] + [bank.coarse_index(method, "database", "lidar")]
    return sum(p.nbytes for p in parts) / 1e6


def _methods(bank: DescriptorBank, skip: Sequence[str] = ()) -> list[str]:
    return [m for m in METHODS if bank.can_run(m, "R2L") and m not in skip]


def _warm(bank: DescriptorBank, queries: Sequence[str], skip: Sequence[str]) -> None:
    """Every descriptor the methods search, before any timing (Joint's signatures come with
    the embeddings its re-rankings search: one forward pass)."""
    for method in _methods(bank, skip):
        for session, modality in [("database", "lidar"), *((q, "radar") for q in queries)]:
            bank.get(method, session, modality)


def build_offline(bank: DescriptorBank, cfg: EvaluationConfig) -> None:
    """What a map builds with its database, not per query, so that no timing counts it: the
    coarse index, the signatures' index and the places' neighbourhood scales."""
    if bank.can_run("joint_exhaustive", "R2L"):
        bank.coarse_index("joint_exhaustive", "database", "lidar")
    if bank.can_run("joint", "R2L"):
        warm_index(bank.get("joint", "database", "lidar"), cfg)
        if cfg.density_neighbours:
            bank.place_scales("joint_rerank", "database", "lidar", cfg.density_neighbours)


def run_scale_study(
    database: PreparedSequence,
    queries: Mapping[str, PreparedSequence],
    pool: PreparedSequence,
    counts: Sequence[int],
    runs: Mapping[str, Path],
    cfg: EvaluationConfig,
    *,
    distances: tuple[float, ...],
    rank_distance: Mapping[str, float],
    twins: PreparedSequence | None = None,
    skip: Sequence[str] = (),
    log: Callable[[str], None] = lambda s: None,
) -> dict[str, Any]:
    """{query set: {N: {method: metrics + ms per query + database MB}}} for each N of `counts`,
    R2L. `rank_distance` is each query set's true-place radius (10 m for GPS-placed real scans,
    the evaluation's threshold for simulated radar, whose poses are exact). With the real scans'
    `twins`, Joint's transfer measure is taken at each N too, under "transfer". The methods in
    `skip` are left out (Scan Context, say, when only the models differ from an earlier run)."""
    counts = sorted(set(counts))
    grown = with_distractors(database, pool, counts[-1])
    embedders = load_embedders(runs, database.radar_sc.shape[1:])
    extra = {} if twins is None else {"twin": twins}
    full = DescriptorBank({"database": grown, **queries, **extra}, embedders, log)
    _warm(full, list(queries), skip)
    timing = cfg.model_copy(update={"tasks": ("R2L",)})
    result: dict[str, Any] = {name: {} for name in queries}
    result["query_sets"] = list(queries)
    result["distances"] = list(distances)
    for n in counts:
        bank = full.head("database", len(database) + n)
        build_offline(bank, timing)
        db_poses = bank.sessions["database"].poses
        ranked = timing.model_copy(update={"max_n": len(db_poses)})
        for name, q in queries.items():
            per_method = {}
            for method in _methods(bank, skip):
                log(f"{n} wrong places, {QUERY_SETS.get(name, name)}: {METHODS[method]}")
                t0 = time.perf_counter()  # the search as a robot runs it: a short ranking
                run_tasks(bank, timing, query_session=name, methods=(method,), with_pr=False)
                seconds = time.perf_counter() - t0
                r = run_tasks(bank, ranked, query_session=name, methods=(method,), with_pr=False)
                per_method[METHODS[method]] = {
                    **scale_metrics(
                        r[method]["R2L"].ranking, q.poses, db_poses, distances, rank_distance[name]
                    ),
                    "ms_per_query": 1000.0 * seconds / len(q),
                    "database_mb": database_megabytes(bank, method),
                }
            result[name][str(n)] = per_method
        if twins is not None and "joint" in embedders:
            transfer = bank_transfer(bank, rank_distance["real"])
            result.setdefault("transfer", {})[str(n)] = transfer
    result["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    result["timed"] = (
        f"retrieval only, batched over each query set, ranking of {timing.max_n}; descriptors, "
        "indexes and scales computed beforehand"
    )
    return result


def scale_table(scale: Mapping[str, Any], queries: str) -> tuple[list[str], list[list[str]]]:
    """(columns, rows) of the scale study for one query set: a row per method and N."""
    distances = scale["distances"]
    cols = ["Method", "wrong places", *(f"R@1 {d:g} m" for d in distances), "median rank",
            "worst rank", "in first 100", "ms / query", "database MB"]  # fmt: skip
    rows = []
    for n, per_method in scale[queries].items():
        for name, m in per_method.items():
            worst = f"{m['worst_rank']:g}" if "worst_rank" in m else "-"
            if m.get("worst_rank_is_lower_bound"):
                worst = ">=" + worst
            rows.append(
                [
                    name,
                    f"{int(n):,}",
                    *(f"{100 * m['recall@1_by_distance'][f'{d:g}']:.0f}" for d in distances),
                    f"{m['median_rank']:g}" if "median_rank" in m else "-",
                    worst,
                    f"{100 * m['share_in_first_100']:.0f} %" if "share_in_first_100" in m else "-",
                    f"{m['ms_per_query']:.1f}",
                    f"{m['database_mb']:.1f}",
                ]
            )
    return cols, rows


def scale_report(scale: Mapping[str, Any]) -> list[str]:
    """The scale study as markdown: a table per query set, then where the places came from."""
    lines = []
    for queries in scale["query_sets"]:
        label = QUERY_SETS.get(queries, f"simulated radar, {queries}")
        lines += [f"## {label} against the database grown by wrong places"]
        lines += ["", *markdown_table(*scale_table(scale, queries)), ""]
    lines += [f"Wrong places from {', '.join(scale['sources'])}; {scale['timed']}.", ""]
    return lines
