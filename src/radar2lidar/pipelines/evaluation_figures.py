"""Which figures an evaluation draws, from its retrievals (the drawing is in plotting/)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from radar2lidar.config import EvaluationConfig
from radar2lidar.evaluation.loop_closure import LoopClosureResult
from radar2lidar.evaluation.metrics import top1_correct
from radar2lidar.evaluation.precision_recall import ground_truth_matrix
from radar2lidar.evaluation.retrieval import Retrieval
from radar2lidar.pipelines.descriptors import DescriptorBank
from radar2lidar.plotting import evaluation as figures
from radar2lidar.vocabulary import METHODS, TASKS


def _case_study(path: Path, r: Retrieval, bank: DescriptorBank, cfg: EvaluationConfig) -> Path:
    """A radar query, its correct lidar match and a wrong one: scan context, embedding, signature.

    The query is the median-index one whose Joint R2L top-1 is correct (else the nearest frame is
    the match); the wrong frame is the most similar one outside d.
    """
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
        r = per.get("R2L")
        if r is None:
            continue
        name = f"{METHODS[m]} R2L"
        if r.similarity is not None:
            if gt is None or gt.shape != r.similarity.shape:
                gt = ground_truth_matrix(q_poses, db_poses, d)
            path = out / f"similarity_{m}_R2L.png"
            written.append(figures.plot_similarity(path, gt, r.similarity, name))
        ok = top1_correct(r.ranking, q_poses, db_poses, d)
        written.append(
            figures.plot_matches(
                out / f"matches_{m}_R2L.png",
                q_poses,
                db_poses,
                r.ranking[:, 0],
                ok,
                f"{name} top-1 at {d:g} m",
            )
        )
    for m, per in loops.items():
        lc = per.get("R2L")
        if lc is None:
            continue
        written.append(
            figures.plot_loops(
                out / f"loops_{m}_R2L.png",
                q_poses,
                lc.top1,
                lc.detected,
                lc.correct,
                f"{METHODS[m]} R2L loop closure",
            )
        )
    if "joint" in retrievals and "R2L" in retrievals["joint"]:
        written.append(_case_study(out / "case_study.png", retrievals["joint"]["R2L"], bank, cfg))
    return [str(p.relative_to(out)) for p in written]
