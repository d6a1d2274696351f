"""The evaluation pipeline: every method on every task, from prepared files to a report.

Core (plain arrays, testable without a model): retrieval for one method on one task (Sec. 4.1).

A task pairs a query modality with a database modality: L2L, R2R, R2L (radar queries against the
lidar-submap database, the paper's main task) and L2R. Learned descriptors are compared by
Euclidean distance; Scan Context by its own shift-searched distance with ring-key candidates for
top-1, as the paper runs it. Similarity is always minus the distance (higher = more alike).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from radar2lidar.baselines.scan_context import (
    candidate_count,
    sc_distance_matrix,
    sc_distance_rows,
    sc_distance_topk,
    scan_context_retrieve,
)
from radar2lidar.config import EvaluationConfig
from radar2lidar.errors import DatasetError
from radar2lidar.evaluation.loop_closure import (
    LoopClosureResult,
    loop_closure,
    loop_closure_streamed,
)
from radar2lidar.evaluation.metrics import (
    nearest_database_distance,
    one_percent_n,
    recall_at_n,
    top1_correct,
)
from radar2lidar.evaluation.precision_recall import (
    ground_truth_matrix,
    pr_full,
    pr_top1,
    pr_topk,
)
from radar2lidar.evaluation.retrieval import knn_from_config, pairwise_distances
from radar2lidar.preprocessing.store import PreparedSequence, load_prepared

# task -> (query modality, database modality)
TASKS: dict[str, tuple[str, str]] = {
    "L2L": ("lidar", "lidar"),
    "R2R": ("radar", "radar"),
    "R2L": ("radar", "lidar"),
    "L2R": ("lidar", "radar"),
}
METHODS: dict[str, str] = {"scan_context": "Scan Context", "disco": "DiSCO", "joint": "Joint"}


@dataclass
class Retrieval:
    ranking: np.ndarray  # [Q, K] database indices, best first
    distances: np.ndarray  # [Q, K] descriptor distances of the ranking
    similarity: np.ndarray | None = None  # full [Q, M] similarity when it fits in memory
    top_similarity: np.ndarray | None = None  # [Q, k] for the streamed PR otherwise
    top_index: np.ndarray | None = None


def ranking_length(n_db: int, cfg: EvaluationConfig) -> int:
    return min(n_db, max(cfg.max_n, one_percent_n(n_db)))


def _fits(n_q: int, n_db: int, cfg: EvaluationConfig) -> bool:
    return n_q * n_db <= cfg.full_matrix_max_pairs


def retrieve_descriptors(
    query: np.ndarray, database: np.ndarray, cfg: EvaluationConfig, *, with_pr: bool = True
) -> Retrieval:
    """Nearest signatures through the configured index, plus what the PR curve needs."""
    k = ranking_length(len(database), cfg)
    streamed = with_pr and not _fits(len(query), len(database), cfg)
    dist, idx = knn_from_config(database, query, max(k, cfg.pr_top_k) if streamed else k, cfg)
    r = Retrieval(idx[:, :k], dist[:, :k])
    if streamed:
        r.top_similarity, r.top_index = -dist, idx
    elif with_pr:
        r.similarity = -pairwise_distances(database, query)
    return r


def _fill_ranking(cand, cand_dist, order, order_dist, k: int):
    """Candidates first (the paper's top-1), then the best remaining frames by full distance."""
    is_cand = (order[:, :, None] == cand[:, None, :]).any(axis=2)
    perm = np.argsort(is_cand, axis=1, kind="stable")[:, : max(0, k - cand.shape[1])]
    ranking = np.concatenate([cand, np.take_along_axis(order, perm, 1)], axis=1)[:, :k]
    dist = np.concatenate([cand_dist, np.take_along_axis(order_dist, perm, 1)], axis=1)[:, :k]
    return ranking, dist


def retrieve_scan_context(
    query: np.ndarray,
    database: np.ndarray,
    cfg: EvaluationConfig,
    *,
    with_pr: bool = True,
    device: str | None = None,
) -> Retrieval:
    """Scan Context: ring-key candidates re-ranked for top-1, all pairs for recall@N and PR."""
    sc = scan_context_retrieve(query, database, cfg.sc_candidate_fraction, device=device)
    if not with_pr:
        return Retrieval(sc.candidates, sc.distances)
    k = ranking_length(len(database), cfg)
    c = candidate_count(len(database), cfg.sc_candidate_fraction)
    if _fits(len(query), len(database), cfg):
        full = sc_distance_matrix(query, database, device=device)
        order = np.argsort(full, axis=1, kind="stable")[:, : min(len(database), k + c)]
        ranking, dist = _fill_ranking(
            sc.candidates, sc.distances, order, np.take_along_axis(full, order, 1), k
        )
        return Retrieval(ranking, dist, similarity=-full)
    top_d, top_i = sc_distance_topk(query, database, max(cfg.pr_top_k, k + c), device=device)
    ranking, dist = _fill_ranking(sc.candidates, sc.distances, top_i, top_d, k)
    return Retrieval(ranking, dist, top_similarity=-top_d, top_index=top_i)


def task_metrics(
    r: Retrieval,
    query_poses: np.ndarray,
    db_poses: np.ndarray,
    cfg: EvaluationConfig,
    distance: float | None = None,
) -> dict:
    """Recall@N under both denominators and, when similarities were kept, PR / max F1 / AUC."""
    d = cfg.distance_threshold if distance is None else distance
    out = recall_at_n(r.ranking, query_poses, db_poses, d, cfg.max_n)
    # the per-query form many place-recognition papers plot: accept each top-1 above a threshold
    matchable = nearest_database_distance(query_poses, db_poses) <= d
    top1 = pr_top1(-r.distances[:, 0], top1_correct(r.ranking, query_poses, db_poses, d), matchable)
    out["top1_pr"] = top1.summary()
    out["top1_max_f1"] = top1.max_f1
    if r.similarity is not None:
        pr = pr_full(r.similarity, ground_truth_matrix(query_poses, db_poses, d))
        out["pr_mode"] = "full"
    elif r.top_similarity is not None:
        pr = pr_topk(r.top_similarity, r.top_index, query_poses, db_poses, d)
        out["pr_mode"] = f"top-{r.top_index.shape[1]}"
    else:
        return out
    out["pr"] = pr.summary()
    out["max_f1"], out["auc"] = pr.max_f1, pr.auc
    # share of true pairs the scored pairs contain: 1 for the full form, < 1 when top-k truncates
    out["pr_coverage"] = float(pr.recall[-1]) if len(pr.recall) else math.nan
    return out


# ---------------------------------------------------------------------------------------------
# Orchestration: prepared files + trained runs -> every method on every task -> report.


def load_sessions(database: Path, query: Path) -> tuple[PreparedSequence, PreparedSequence]:
    """Both prepared sessions, checked to share one polar grid (else retrieval is meaningless)."""
    db, q = load_prepared(database), load_prepared(query)
    if db.radar_sc.shape[1:] != q.radar_sc.shape[1:]:
        raise DatasetError(
            query,
            f"polar grid {q.radar_sc.shape[1:]} differs from the database's "
            f"{db.radar_sc.shape[1:]} ({database})",
        )
    if len(db) == 0 or len(q) == 0:
        raise DatasetError(database if len(db) == 0 else query, "holds no frames")
    return db, q


def settings_warnings(db: PreparedSequence, q: PreparedSequence) -> list[str]:
    """Representation settings that differ between the sessions (allowed, rarely intended)."""
    a, b = db.config.model_dump(), q.config.model_dump()
    return [
        f"representation.{k} differs: database {a[k]!r}, query {b[k]!r}" for k in a if a[k] != b[k]
    ]


def load_embedders(
    joint: Path | None,
    disco_radar: Path | None,
    disco_lidar: Path | None,
    grid: tuple[int, int] | None = None,
) -> dict[str, Any]:
    """Trained runs by role, each checked to be of the method its flag says and, when `grid`
    (rings, sectors) is given, to have been trained on images of that size."""
    wanted = {"joint": joint, "disco-radar": disco_radar, "disco-lidar": disco_lidar}
    out = {}
    for role, run in wanted.items():
        if run is None:
            continue
        from radar2lidar.training.embed import load_embedder  # lazy: pulls in torch models

        emb = load_embedder(Path(run))
        if emb.method != role:
            raise DatasetError(run, f"is a {emb.method!r} run, but was given as the {role} model")
        shape = tuple(getattr(emb, "shape", ()) or ())
        if grid is not None and shape and shape != tuple(grid):
            raise DatasetError(
                run, f"was trained on {shape} polar images, the sessions hold {tuple(grid)}"
            )
        out[role] = emb
    return out


class DescriptorBank:
    """Each method's descriptors per (session, modality), computed once and reused."""

    def __init__(
        self,
        sessions: Mapping[str, PreparedSequence],
        embedders: Mapping[str, Any],
        log: Callable[[str], None] = lambda s: None,
    ):
        self.sessions, self.embedders, self.log = sessions, embedders, log
        self._cache: dict[tuple[str, str, str], np.ndarray] = {}

    def embedder(self, method: str, modality: str) -> Any | None:
        if method == "joint":
            return self.embedders.get("joint")
        if method == "disco":
            return self.embedders.get(f"disco-{modality}")
        return None

    def can_run(self, method: str, task: str) -> bool:
        if method == "scan_context":
            return True
        return all(self.embedder(method, m) is not None for m in TASKS[task])

    def get(self, method: str, session: str, modality: str) -> np.ndarray:
        key = (method, session, modality)
        if key not in self._cache:
            seq = self.sessions[session]
            if method == "scan_context":
                # uint8 as stored: the cosine ignores scale, and chunks convert as they go
                self._cache[key] = seq.radar_sc if modality == "radar" else seq.lidar_sc
            else:
                emb = self.embedder(method, modality)
                self.log(f"{METHODS[method]} signatures of the {session} {modality} frames")
                self._cache[key] = emb.signatures(seq.images(modality), modality)
        return self._cache[key]


def run_tasks(
    bank: DescriptorBank,
    cfg: EvaluationConfig,
    *,
    db_session: str = "database",
    query_session: str = "query",
    with_pr: bool = True,
    methods: tuple[str, ...] = tuple(METHODS),
    log: Callable[[str], None] = lambda s: None,
) -> dict[str, dict[str, Retrieval]]:
    """Retrieval of every runnable method on every task: {method: {task: Retrieval}}."""
    out: dict[str, dict[str, Retrieval]] = {}
    for method in methods:
        for task, (q_mod, db_mod) in TASKS.items():
            if task not in cfg.tasks or not bank.can_run(method, task):
                continue
            log(f"{METHODS[method]} {task}")
            q = bank.get(method, query_session, q_mod)
            db = bank.get(method, db_session, db_mod)
            fn = retrieve_scan_context if method == "scan_context" else retrieve_descriptors
            out.setdefault(method, {})[task] = fn(q, db, cfg, with_pr=with_pr)
    return out


def _self_similarity_rows(method: str, q: np.ndarray, db: np.ndarray, chunk: int = 512):
    """Yield (start, similarity rows) of one session against itself, chunk by chunk."""
    if method == "scan_context":
        for s, dist in sc_distance_rows(q, db):
            yield s, -dist
        return
    for s in range(0, len(q), chunk):
        yield s, -pairwise_distances(db, q[s : s + chunk])


def run_loop_closure(
    bank: DescriptorBank, cfg: EvaluationConfig, session: str, log=lambda s: None
) -> dict[str, dict[str, LoopClosureResult]]:
    """Single-session loop closure of every runnable method on every task, one session.

    Scan Context ranks by its full distance here (no ring-key stage): the detector must see
    every earlier frame, and the matrix is needed for the pair-wise PR anyway. Sessions whose
    self-pairs exceed evaluation.full_matrix_max_pairs are streamed in row blocks.
    """
    poses = bank.sessions[session].poses
    full = len(poses) ** 2 <= cfg.full_matrix_max_pairs
    d, w = cfg.distance_threshold, cfg.loop_exclusion_frames
    out: dict[str, dict[str, LoopClosureResult]] = {}
    for method in METHODS:
        for task, (q_mod, db_mod) in TASKS.items():
            if task not in cfg.tasks or not bank.can_run(method, task):
                continue
            log(f"loop closure {METHODS[method]} {task}")
            q = bank.get(method, session, q_mod)
            rows = _self_similarity_rows(method, q, bank.get(method, session, db_mod))
            if full:
                sim = np.concatenate([block for _, block in rows])
                result = loop_closure(sim, poses, d, w)
            else:
                result = loop_closure_streamed(rows, poses, d, w, cfg.pr_top_k)
            out.setdefault(method, {})[task] = result
    return out


def _session_info(path: Path, seq: PreparedSequence) -> dict:
    return {"path": str(path), "name": seq.name, "frames": len(seq), "source": seq.source}


def make_logger(progress: bool) -> Callable[[str], None]:
    if not progress:
        return lambda s: None
    from rich.console import Console

    console = Console(stderr=True, log_path=False)
    return lambda s: console.log(s)


def _case_study(path: Path, r: Retrieval, bank: DescriptorBank, cfg: EvaluationConfig) -> Path:
    """A radar query, its correct lidar match and a wrong one: scan context, embedding, signature.

    The query is the median-index one whose Joint R2L top-1 is correct (else the nearest frame is
    the match); the wrong frame is the most similar one outside d.
    """
    from radar2lidar.evaluation import figures

    q_seq, db_seq = bank.sessions["query"], bank.sessions["database"]
    d = cfg.distance_threshold
    correct = top1_correct(r.ranking, q_seq.poses, db_seq.poses, d)
    ok = np.flatnonzero(correct)
    i = int(ok[len(ok) // 2]) if len(ok) else len(q_seq) // 2
    gap = np.linalg.norm(db_seq.poses[:, :2] - q_seq.poses[i, :2], axis=1)
    match = int(r.ranking[i, 0]) if len(ok) else int(np.argmin(gap))
    if r.similarity is not None:
        wrong = int(np.argmax(np.where(gap > d, r.similarity[i], -np.inf)))
    else:
        far = [j for j in r.ranking[i] if gap[j] > d]
        wrong = int(far[0]) if far else int(np.argmax(gap))
    emb = bank.embedder("joint", "radar")
    rows = []
    sig_q = bank.get("joint", "query", "radar")[i]
    for label, seq, j, mod in (
        (f"radar query {i}", q_seq, i, "radar"),
        (f"lidar match {match}\n{gap[match]:.1f} m away", db_seq, match, "lidar"),
        (f"lidar wrong {wrong}\n{gap[wrong]:.0f} m away", db_seq, wrong, "lidar"),
    ):
        img = seq.images(mod)[j : j + 1]
        sig = bank.get("joint", "query" if seq is q_seq else "database", mod)[j]
        if mod == "lidar":
            label += f"\nsignature dist. {np.linalg.norm(sig - sig_q):.3g}"
        rows.append((label, img[0], emb.embeddings(img, mod)[0], sig))
    return figures.plot_case_study(path, rows)


def write_figures(
    out: Path,
    metrics: dict,
    retrievals: Mapping[str, Mapping[str, Retrieval]],
    loops: Mapping[str, Mapping[str, LoopClosureResult]],
    bank: DescriptorBank,
    cfg: EvaluationConfig,
) -> list[str]:
    """Every PNG of an evaluation; returns their names relative to `out`."""
    from radar2lidar.evaluation import figures

    q_poses, db_poses = bank.sessions["query"].poses, bank.sessions["database"].poses
    d = cfg.distance_threshold
    written: list[Path] = []
    for task in TASKS:
        curves = {
            METHODS[m]: per[task]["pr"]
            for m, per in metrics["results"].items()
            if task in per and "pr" in per[task]
        }
        if curves:
            written.append(figures.plot_pr_curves(out / f"pr_{task}.png", task, curves))
    gt = None
    for m, per in retrievals.items():
        for task, r in per.items():
            if task != "R2L":
                continue
            name = f"{METHODS[m]} {task}"
            if r.similarity is not None:
                if gt is None or gt.shape != r.similarity.shape:
                    gt = ground_truth_matrix(q_poses, db_poses, d)
                path = out / f"similarity_{m}_{task}.png"
                written.append(figures.plot_similarity(path, gt, r.similarity, name))
            ok = top1_correct(r.ranking, q_poses, db_poses, d)
            path = out / f"matches_{m}_{task}.png"
            written.append(
                figures.plot_matches(
                    path, q_poses, db_poses, r.ranking[:, 0], ok, f"{name} top-1 at {d:g} m"
                )
            )
    for m, per in loops.items():
        for task, lc in per.items():
            if task != "R2L":
                continue
            path = out / f"loops_{m}_{task}.png"
            written.append(
                figures.plot_loops(
                    path,
                    q_poses,
                    lc.top1,
                    lc.detected,
                    lc.correct,
                    f"{METHODS[m]} {task} loop closure",
                )
            )
    if "joint" in retrievals and "R2L" in retrievals["joint"]:
        written.append(_case_study(out / "case_study.png", retrievals["joint"]["R2L"], bank, cfg))
    return [str(p.relative_to(out)) for p in written]


def evaluate(
    database: Path,
    query: Path,
    out: Path,
    cfg: EvaluationConfig,
    *,
    joint: Path | None = None,
    disco_radar: Path | None = None,
    disco_lidar: Path | None = None,
    progress: bool = True,
    loop_closure: bool = False,
    figures: bool = True,
) -> dict:
    """Every method on every task (Scan Context always; DiSCO and Joint when given).

    Writes out/metrics.json and out/results.md atomically, the PNG figures when `figures`, and
    returns the metrics dict. `loop_closure` adds the query session against itself.
    """
    from radar2lidar.evaluation.report import write_report

    database, query, out = Path(database), Path(query), Path(out)
    log = make_logger(progress)
    db_seq, q_seq = load_sessions(database, query)
    embedders = load_embedders(joint, disco_radar, disco_lidar, db_seq.radar_sc.shape[1:])
    warnings = settings_warnings(db_seq, q_seq)
    for w in warnings:
        log(f"[yellow]warning[/]: {w}")
    bank = DescriptorBank({"database": db_seq, "query": q_seq}, embedders, log)
    t0 = time.perf_counter()
    retrievals = run_tasks(bank, cfg, log=log)
    metrics: dict[str, Any] = {
        "distance_threshold": cfg.distance_threshold,
        "loop_exclusion_frames": cfg.loop_exclusion_frames,
        "database": _session_info(database, db_seq),
        "query": _session_info(query, q_seq),
        "models": {
            k: str(v)
            for k, v in {
                "joint": joint,
                "disco-radar": disco_radar,
                "disco-lidar": disco_lidar,
            }.items()
            if v is not None
        },
        "evaluation": cfg.model_dump(mode="json"),
        "warnings": warnings,
        "results": {
            m: {t: task_metrics(r, q_seq.poses, db_seq.poses, cfg) for t, r in per.items()}
            for m, per in retrievals.items()
        },
    }
    loops = run_loop_closure(bank, cfg, "query", log) if loop_closure else {}
    if loops:
        big = len(q_seq) ** 2 > cfg.full_matrix_max_pairs
        metrics["loop_closure_pr_mode"] = f"top-{cfg.pr_top_k}" if big else "full"
    if loops:
        metrics["loop_closure"] = {
            m: {t: r.summary() for t, r in per.items()} for m, per in loops.items()
        }
    metrics["seconds"] = round(time.perf_counter() - t0, 2)
    out.mkdir(parents=True, exist_ok=True)
    if figures:
        log("figures")
        metrics["figures"] = write_figures(out, metrics, retrievals, loops, bank, cfg)
    write_report(metrics, out)
    return metrics
