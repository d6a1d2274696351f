"""`benchmark paper`: the paper's protocol (Yin et al. 2021, Sec. 4) on the real datasets.

Oxford: Joint and DiSCO train on the 10/01/2019 drive away from the evaluated stretch; that
stretch is the database and the 11/01/2019 drive along it the query. Riverside and KAIST: 02 is
the database and 01 the query, searched with the Oxford-trained models (the paper's
generalisation test). Beside them runs the shipped sim2real model, trained on no real data.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from functools import partial
from pathlib import Path
from typing import Any

from radar2lidar.config import Radar2LidarConfig
from radar2lidar.datasets.dataset_check import check_paper_datasets
from radar2lidar.datasets.frame_span import open_frame_span
from radar2lidar.datasets.paper_sessions import PAPER_SESSIONS, SessionPair
from radar2lidar.io_utils import write_json_atomic, write_text_atomic
from radar2lidar.pipelines.map_drives import cropped_spans
from radar2lidar.pipelines.paper_report import (
    EVALUATED,
    PAPER_TASKS,
    TRAINED,
    ZERO_SHOT,
    ZERO_SHOT_METHODS,
    paper_markdown,
    pr_curves,
    summarise,
)
from radar2lidar.pipelines.splits import stretch_split
from radar2lidar.pipelines.stages import StageTimer, prepare_all, train_methods

# The authors evaluate seq01's frames 7600-8300 against seq07's 6350-6950 (1-based; their
# matlab/evaluate_recall@1/scancontext/run.m, after RaLL's split). On the real seq01
# (poses_seq01.txt) that is 7.35-8.17 km of the route's 9.02 km, and seq07's frames cover the
# same fractions of its own drive. As fractions of the distance driven the stretch lands in
# the same streets on any drive of the route, whatever its frame rate, stops or --max-km.
OXFORD_TEST_STRETCH = (0.814, 0.906)
TRAIN_GAP_M = 30.0  # no training frame this close to an evaluated place
LOOP_CLOSURE_PLACE = "kaist"  # the paper's single-session loop closure (Fig. 5)


def prepare_pair(
    cfg: Radar2LidarConfig,
    folders: tuple[Path, Path],
    out_dir: Path,
    max_km: float | None,
    progress: bool,
) -> tuple[Path, Path]:
    """Prepare a place's two sessions, whole or (with `max_km`) the database's first
    kilometres and the query's pass along them; prepared files are reused when up to date."""
    from radar2lidar.datasets.factory import open_sequence

    openers = None
    if max_km is not None:
        seqs = [open_sequence(f) for f in folders]
        spans = cropped_spans([s.poses for s in seqs], max_km, list(folders))
        openers = [partial(open_frame_span, start=a, stop=b) for a, b in spans]
    db, q = prepare_all(cfg, folders, out_dir, progress, openers)
    return db, q


def run_paper_benchmark(
    roots: Mapping[str, Path],
    out: Path,
    cfg: Radar2LidarConfig,
    *,
    sessions: tuple[SessionPair, ...] = PAPER_SESSIONS,
    max_km: float | None = None,
    sweeps: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Every method on the three places; writes OUT/metrics.json and OUT/results.md (Tables 3
    and 4 in the paper's layout), each place's own evaluation under OUT/<place>/, and returns
    the summary. A re-run reuses prepared sessions, finished trainings and every place's
    evaluations whose inputs are unchanged."""
    from radar2lidar.inference.pretrained import joint_run
    from radar2lidar.pipelines.evaluate import evaluate
    from radar2lidar.plotting.evaluation import plot_pr_curves

    folders = check_paper_datasets(roots, sessions)  # before anything is written
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg.save(out / "config.yaml")
    places = [s.place for s in sessions]
    timer = StageTimer(len(places) * 2 + 3 + (2 if sweeps else 0), log)
    prepared = {
        p: timer(
            f"prepare {p}",
            lambda p=p: prepare_pair(cfg, folders[p], out / "prepared", max_km, progress),
        )
        for p in places
    }
    (train, database, query), split = stretch_split(
        *prepared["oxford"], out / "oxford", OXFORD_TEST_STRETCH, gap_m=TRAIN_GAP_M
    )
    pairs = {**prepared, "oxford": (database, query)}
    models = train_methods(cfg, train, out / "runs", timer, progress=progress)
    rep = cfg.representation
    shipped = joint_run(None, grid=(rep.rings, rep.sectors), log=log)
    evaluations: dict[str, dict[str, dict]] = {}
    for p in places:
        db, q = pairs[p]

        def both(p=p, db=db, q=q) -> dict[str, dict]:
            trained = evaluate(
                db, q, out / p / TRAINED, cfg.evaluation, runs=models, progress=progress,
                loop_closure=p == LOOP_CLOSURE_PLACE, methods=EVALUATED,
            )  # fmt: skip
            if shipped is None:
                return {TRAINED: trained}
            zero_shot = evaluate(
                db, q, out / p / ZERO_SHOT, cfg.evaluation, runs={"joint": shipped},
                progress=progress, methods=ZERO_SHOT_METHODS,
            )  # fmt: skip
            return {TRAINED: trained, ZERO_SHOT: zero_shot}

        inputs = _inputs(db, q, {**models, ZERO_SHOT: shipped}, cfg)
        evaluations[p] = timer(
            f"evaluate {p}", lambda p=p, i=inputs, b=both: _reused_or(out / p, i, b)
        )
    for p, per_model in evaluations.items():
        for task in PAPER_TASKS:
            if curves := pr_curves(per_model, task):
                plot_pr_curves(out / p / f"pr_{task}.png", f"{p} {task}", curves)
    if sweeps:
        _sweeps(cfg, train, database, query, out / "sweeps", models, timer, progress)
    summary = summarise(evaluations, sessions, split, models, shipped)
    summary["timings_s"] = timer.timings
    summary["protocol"] = {
        "max_km": max_km,
        "preset": cfg.preset,
        "oxford_test_stretch": list(OXFORD_TEST_STRETCH),
        "train_gap_m": TRAIN_GAP_M,
    }
    write_json_atomic(out / "metrics.json", summary)
    write_text_atomic(out / "results.md", paper_markdown(summary))
    return summary


def _inputs(db: Path, q: Path, runs: Mapping[str, Path | None], cfg: Radar2LidarConfig) -> dict:
    """What a place's evaluations depend on: the prepared sessions' content, each model's
    newest checkpoint and the evaluation settings."""
    from radar2lidar.model.checkpoint import latest_checkpoint
    from radar2lidar.preprocessing.store import prepared_content_digest

    return {
        "prepared": {str(f): prepared_content_digest(f) for f in (db, q)},
        "models": {k: v and str(latest_checkpoint(v) or v) for k, v in runs.items()},
        "evaluation": cfg.evaluation.model_dump(mode="json"),
    }


def _reused_or(folder: Path, inputs: dict, evaluate_both: Callable[[], dict]) -> dict:
    """A place's evaluations from a finished run with the same inputs, or made now (so a run
    killed during one place's evaluation redoes only that place)."""
    record = folder / "inputs.json"
    if record.is_file() and json.loads(record.read_text()) == inputs:
        found = {m: folder / m / "metrics.json" for m in (TRAINED, ZERO_SHOT)}
        return {m: json.loads(f.read_text()) for m, f in found.items() if f.is_file()}
    evaluations = evaluate_both()
    write_json_atomic(record, inputs)
    return evaluations


def _sweeps(
    cfg: Radar2LidarConfig,
    train: list[Path],
    database: Path,
    query: Path,
    out: Path,
    models: Mapping[str, Path],
    timer: StageTimer,
    progress: bool,
) -> None:
    """Fig. 4A and 4B on Oxford: recall@1 against the distance threshold and the margin."""
    from radar2lidar.pipelines.sweeps import sweep_distance, sweep_training

    timer(
        "sweep distance",
        lambda: sweep_distance(
            database, query, out, cfg.evaluation, runs=models, progress=progress
        ),
    )
    timer(
        "sweep margin",
        lambda: sweep_training("margin", cfg, train, database, query, out, progress=progress),
    )
