"""Parameter sweeps of the paper's Fig. 4: recall@1 against the distance threshold d (4A), the
triplet margin m (4B) and the architecture variant (4C).

The distance sweep re-scores one retrieval at every d (the ranking does not depend on d). The
margin and variant sweeps train one joint model per value into OUT/runs/ (resuming finished or
interrupted runs, so a sweep can be restarted) and score it on the same sessions. Each writes a
CSV and a PNG.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from radar2lidar.config import EvaluationConfig, Radar2LidarConfig
from radar2lidar.evaluation.metrics import recall_at_n
from radar2lidar.io_utils import write_csv_atomic
from radar2lidar.pipelines.descriptors import DescriptorBank, load_embedders, load_sessions
from radar2lidar.pipelines.evaluate import run_tasks
from radar2lidar.pipelines.stages import make_logger
from radar2lidar.vocabulary import METHODS, VARIANTS


def _score(bank: DescriptorBank, cfg: EvaluationConfig, distances, methods, log) -> list[dict]:
    retrievals = run_tasks(bank, cfg, with_pr=False, methods=methods, log=log)
    q_poses = bank.sessions["query"].poses
    db_poses = bank.sessions["database"].poses
    rows = []
    for d in distances:
        for m, per in retrievals.items():
            for task, r in per.items():
                rec = recall_at_n(r.ranking, q_poses, db_poses, float(d), 1)
                rows.append(
                    {
                        "distance_m": float(d),
                        "method": m,
                        "task": task,
                        "recall_at_1": rec["recall@1"],
                        "recall_at_1_matched": rec["recall@1_matched"],
                    }
                )
    return rows


def _series(rows: list[dict], key: str, x_values: Sequence) -> dict[str, list[float]]:
    """{'Joint R2L': [recall@1 per x]} from sweep rows."""
    out: dict[str, list[float]] = {}
    for x in x_values:
        for r in rows:
            if r[key] == x:
                out.setdefault(f"{METHODS[r['method']]} {r['task']}", []).append(r["recall_at_1"])
    return out


def sweep_distance(
    database: Path,
    query: Path,
    out: Path,
    cfg: EvaluationConfig,
    *,
    runs: Mapping[str, Path | None] | None = None,
    distances: Sequence[float] | None = None,
    progress: bool = True,
) -> list[dict]:
    """Recall@1 of every method and task at each distance threshold (Fig. 4A).

    Writes OUT/sweep_distance.csv and OUT/sweep_distance.png; returns the CSV rows.
    """
    from radar2lidar.plotting.evaluation import plot_sweep

    out = Path(out)
    distances = list(cfg.sweep_distances if distances is None else distances)
    db, q = load_sessions(Path(database), Path(query))
    runs = {k: v for k, v in (runs or {}).items() if v is not None}
    embedders = load_embedders(runs, db.radar_sc.shape[1:])
    bank = DescriptorBank({"database": db, "query": q}, embedders)
    rows = _score(bank, cfg, distances, tuple(METHODS), make_logger(progress))
    write_csv_atomic(out / "sweep_distance.csv", rows)
    plot_sweep(
        out / "sweep_distance.png",
        distances,
        _series(rows, "distance_m", distances),
        "distance threshold d (m)",
        "Recall@1 against d",
    )
    return rows


def sweep_training(
    parameter: str,
    cfg: Radar2LidarConfig,
    train_paths: Sequence[Path],
    database: Path,
    query: Path,
    out: Path,
    *,
    values: Sequence[Any] | None = None,
    progress: bool = True,
) -> list[dict]:
    """Train a joint model per margin (Fig. 4B) or per variant (Fig. 4C) and score each.

    Writes OUT/sweep_<parameter>.csv and .png, and the runs under OUT/runs/; returns the rows.
    """
    from radar2lidar.plotting.evaluation import plot_sweep
    from radar2lidar.training.trainer import train

    if parameter == "margin":
        values = list(cfg.evaluation.sweep_margins if values is None else values)
    elif parameter == "variant":
        values = list(VARIANTS if values is None else values)
    else:
        raise ValueError(f"parameter must be 'margin' or 'variant', not {parameter!r}")
    out = Path(out)
    log = make_logger(progress)
    db, q = load_sessions(Path(database), Path(query))
    rows: list[dict] = []
    for value in values:
        tree = cfg.model_dump()
        tree["training"]["method"] = "joint"
        if parameter == "margin":
            tree["training"]["margin"] = float(value)
        else:
            tree["model"]["variant"] = value
        run_cfg = Radar2LidarConfig.model_validate(tree)
        run_dir = out / "runs" / f"{parameter}_{value}"
        log(f"training {parameter} = {value} -> {run_dir}")
        run = train(run_cfg, list(train_paths), run_dir, resume=True, progress=progress)
        bank = DescriptorBank(
            {"database": db, "query": q}, load_embedders({"joint": run}, db.radar_sc.shape[1:])
        )
        d = cfg.evaluation.distance_threshold
        for r in _score(bank, cfg.evaluation, [d], ("joint",), log):
            rows.append({parameter: value, **r, "run": str(run)})
    write_csv_atomic(out / f"sweep_{parameter}.csv", rows)
    label = "triplet margin m" if parameter == "margin" else "architecture variant"
    plot_sweep(
        out / f"sweep_{parameter}.png",
        values,
        _series(rows, parameter, values),
        label,
        f"Recall@1 against the {label}",
    )
    return rows
