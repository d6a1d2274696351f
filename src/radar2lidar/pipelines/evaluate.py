"""`evaluate`: every method on every task, from prepared files and trained runs to a report.

A task pairs a query modality with a database modality (vocabulary.TASKS). Scan Context always
runs; each learned method runs on the tasks its trained networks cover.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from radar2lidar.baselines.scan_context import sc_distance_rows
from radar2lidar.config import EvaluationConfig
from radar2lidar.evaluation.exhaustive_rerank import exhaustive_rerank
from radar2lidar.evaluation.knn import pairwise_distances
from radar2lidar.evaluation.loop_closure import (
    LoopClosureResult,
    loop_closure,
    loop_closure_streamed,
)
from radar2lidar.evaluation.member_shortlist import member_shortlist
from radar2lidar.evaluation.rerank import ScanContextTerm, rerank
from radar2lidar.evaluation.retrieval import (
    Retrieval,
    fits_in_memory,
    ranking_length,
    retrieve_descriptors,
    retrieve_scan_context,
)
from radar2lidar.evaluation.scoring import task_metrics
from radar2lidar.io_utils import locks_output
from radar2lidar.pipelines.descriptors import (
    DescriptorBank,
    load_embedders,
    load_sessions,
    model_settings,
    settings_warnings,
)
from radar2lidar.pipelines.report import write_report
from radar2lidar.pipelines.stages import make_logger
from radar2lidar.preprocessing.store import PreparedSequence
from radar2lidar.vocabulary import METHODS, RERANK_METHODS, SCAN_CONTEXT_METHODS, TASKS

Log = Callable[[str], None]


def _runnable(bank: DescriptorBank, cfg: EvaluationConfig, methods) -> Iterator[tuple[str, str]]:
    """(method, task) pairs the configuration asks for and the given runs can serve."""
    for method in methods:
        for task in TASKS:
            if task in cfg.tasks and bank.can_run(method, task):
                yield method, task


def run_tasks(
    bank: DescriptorBank,
    cfg: EvaluationConfig,
    *,
    db_session: str = "database",
    query_session: str = "query",
    with_pr: bool = True,
    methods: tuple[str, ...] = tuple(METHODS),
    log: Log = lambda s: None,
) -> dict[str, dict[str, Retrieval]]:
    """Retrieval of every runnable method on every task: {method: {task: Retrieval}}."""
    out: dict[str, dict[str, Retrieval]] = {}
    for method, task in _runnable(bank, cfg, methods):
        q_mod, db_mod = TASKS[task]
        log(f"{METHODS[method]} {task}")
        q = bank.get(method, query_session, q_mod)
        db = bank.get(method, db_session, db_mod)
        if method in SCAN_CONTEXT_METHODS:
            exhaustive = method == "scan_context_exhaustive"
            r = retrieve_scan_context(q, db, cfg, with_pr=with_pr, exhaustive=exhaustive)
        elif method in RERANK_METHODS:
            r = _rerank(bank, cfg, method, (query_session, db_session), task)
        else:
            r = retrieve_descriptors(q, db, cfg, with_pr=with_pr)
        out.setdefault(method, {})[task] = r
    return out


def _rerank(
    bank: DescriptorBank, cfg: EvaluationConfig, method: str, sessions: tuple[str, str], task: str
) -> Retrieval:
    """A re-ranking method on (query session, database session), with Scan Context's term when
    its weight is set."""
    (q_session, db_session), (q_mod, db_mod) = sessions, TASKS[task]
    q_emb = bank.embeddings(method, q_session, q_mod)
    db_emb = bank.embeddings(method, db_session, db_mod)
    term = None
    if cfg.rerank_scan_context_weight > 0:
        term = ScanContextTerm(
            bank.get("scan_context_exhaustive", q_session, q_mod),
            bank.get("scan_context_exhaustive", db_session, db_mod),
            cfg.rerank_scan_context_weight,
        )
    db_size = len(db_emb)
    if method == "joint_exhaustive":
        index = bank.coarse_index(method, db_session, db_mod)
        return exhaustive_rerank(
            q_emb,
            db_emb,
            ranking_length(db_size, cfg),
            candidates=cfg.exhaustive_candidates,
            index=index,
            scan_context=term,
        )
    scales = None
    if cfg.density_neighbours:
        scales = bank.place_scales(method, db_session, db_mod, cfg.density_neighbours)
    # a shortlist as long as the re-ranking needs, beyond the reported ranking
    candidates = cfg.rerank_length(model_settings(bank.embedder(method, q_mod)))
    first = member_shortlist(
        bank.get(method, db_session, db_mod),
        bank.get(method, q_session, q_mod),
        bank.embedder(method, q_mod).members,
        max(ranking_length(db_size, cfg), candidates),
        cfg,
        scales,
    )
    return rerank(first, q_emb, db_emb, candidates, term)


def _self_similarity_rows(method: str, q: np.ndarray, db: np.ndarray, chunk: int = 512):
    """Yield (start, similarity rows) of one session against itself, chunk by chunk."""
    if method in SCAN_CONTEXT_METHODS:
        for s, dist in sc_distance_rows(q, db):
            yield s, -dist
        return
    for s in range(0, len(q), chunk):
        yield s, -pairwise_distances(db, q[s : s + chunk])


def run_loop_closure(
    bank: DescriptorBank, cfg: EvaluationConfig, session: str, log: Log = lambda s: None
) -> dict[str, dict[str, LoopClosureResult]]:
    """Single-session loop closure of every runnable method on every task, one session.

    Scan Context ranks by its full distance here (no ring-key stage): the detector must see
    every earlier frame, and the matrix is needed for the pair-wise PR anyway, so it runs once,
    as the exhaustive method. Sessions whose self-pairs exceed
    evaluation.full_matrix_max_pairs are streamed in row blocks.
    """
    poses = bank.sessions[session].poses
    full = fits_in_memory(len(poses), len(poses), cfg)
    d, w = cfg.distance_threshold, cfg.loop_exclusion_frames
    out: dict[str, dict[str, LoopClosureResult]] = {}
    # Scan Context searches every frame here anyway, and a re-ranking has no full matrix
    methods = [m for m in METHODS if m != "scan_context" and m not in RERANK_METHODS]
    for method, task in _runnable(bank, cfg, methods):
        q_mod, db_mod = TASKS[task]
        log(f"loop closure {METHODS[method]} {task}")
        q = bank.get(method, session, q_mod)
        rows = _self_similarity_rows(method, q, bank.get(method, session, db_mod))
        if full:
            result = loop_closure(np.concatenate([block for _, block in rows]), poses, d, w)
        else:
            result = loop_closure_streamed(rows, poses, d, w, cfg.pr_top_k)
        out.setdefault(method, {})[task] = result
    return out


def _session_info(path: Path, seq: PreparedSequence) -> dict:
    return {"path": str(path), "name": seq.name, "frames": len(seq), "source": seq.source}


@locks_output
def evaluate(
    database: Path,
    query: Path,
    out: Path,
    cfg: EvaluationConfig,
    *,
    runs: Mapping[str, Path | None] | None = None,
    progress: bool = True,
    loop_closure: bool = False,
    figures: bool = True,
    methods: tuple[str, ...] = tuple(METHODS),
) -> dict:
    """Every method on every task: Scan Context always, the learned methods whose training runs
    (keyed by training method: 'joint', 'disco-radar', 'disco-lidar') are given.

    Writes out/metrics.json and out/results.md atomically, the PNG figures when `figures`, and
    returns the metrics dict. `loop_closure` adds the query session against itself; `methods`
    limits the evaluated methods (a second model's rows need no second Scan Context).
    """
    database, query, out = Path(database), Path(query), Path(out)
    runs = {k: v for k, v in (runs or {}).items() if v is not None}
    log = make_logger(progress)
    db_seq, q_seq = load_sessions(database, query)
    embedders = load_embedders(runs, db_seq.radar_sc.shape[1:])
    warnings = settings_warnings(db_seq, q_seq)
    for w in warnings:
        log(f"[yellow]warning[/]: {w}")
    bank = DescriptorBank({"database": db_seq, "query": q_seq}, embedders, log)
    t0 = time.perf_counter()
    retrievals = run_tasks(bank, cfg, methods=methods, log=log)
    metrics: dict[str, Any] = {
        "distance_threshold": cfg.distance_threshold,
        "loop_exclusion_frames": cfg.loop_exclusion_frames,
        "database": _session_info(database, db_seq),
        "query": _session_info(query, q_seq),
        "models": {k: str(v) for k, v in runs.items()},
        "evaluation": cfg.model_dump(mode="json"),
        "warnings": warnings,
        "results": {
            m: {t: task_metrics(r, q_seq.poses, db_seq.poses, cfg) for t, r in per.items()}
            for m, per in retrievals.items()
        },
    }
    loops = run_loop_closure(bank, cfg, "query", log) if loop_closure else {}
    if loops:
        big = not fits_in_memory(len(q_seq), len(q_seq), cfg)
        metrics["loop_closure_pr_mode"] = f"top-{cfg.pr_top_k}" if big else "full"
        metrics["loop_closure"] = {
            m: {t: r.summary() for t, r in per.items()} for m, per in loops.items()
        }
    metrics["seconds"] = round(time.perf_counter() - t0, 2)
    out.mkdir(parents=True, exist_ok=True)
    if figures:
        from radar2lidar.pipelines.evaluation_figures import write_figures

        log("figures")
        metrics["figures"] = write_figures(out, metrics, retrievals, loops, bank, cfg)
    write_report(metrics, out)
    return metrics
