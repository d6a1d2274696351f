"""The recipe of the shipped pretrained model: simulate towns, prepare them, train one joint run
(of `model.members` networks, each its own seed: `training.trainer`).

Nothing real enters it: the towns are procedural (`simulation.towns` of them, seeds from
`simulation.seed`), each driven `simulation.sessions` times, and every town is its own world, so
places of different towns are never positives. Every stage resumes. The run's last checkpoint is
also written as a small folder with only what inference needs (config, weights, a model card
with the weights' SHA-256): that folder is what the package ships as `pretrained/<preset>`.
"""

from __future__ import annotations

import hashlib
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

from radar2lidar.config import Radar2LidarConfig
from radar2lidar.io_utils import atomic_directory, locks_output, write_json_atomic
from radar2lidar.pipelines.stages import StageTimer, prepare_all


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def town_dirs(root: Path, towns: int) -> list[Path]:
    return [Path(root) / f"town_{k:02d}" for k in range(towns)]


def export_for_inference(run: Path, out: Path, card: dict[str, Any]) -> dict[str, Any]:
    """Copy a run's config and last weights into `out` (a run layout that `load_embedder`
    opens), with `model_card.json`: the card's fields plus the weights' size and SHA-256."""
    from radar2lidar.model.checkpoint import CHECKPOINTS, CONFIG_NAME, MODEL_FILE, latest_checkpoint

    ckpt = latest_checkpoint(run)
    if ckpt is None:
        raise FileNotFoundError(f"{run}: no finished checkpoint to export")
    weights = ckpt / MODEL_FILE
    with atomic_directory(out) as tmp:
        (tmp / CHECKPOINTS / ckpt.name).mkdir(parents=True)
        shutil.copyfile(run / CONFIG_NAME, tmp / CONFIG_NAME)
        shutil.copyfile(weights, tmp / CHECKPOINTS / ckpt.name / MODEL_FILE)
        full = {**card, "weights": f"{CHECKPOINTS}/{ckpt.name}/{MODEL_FILE}",
                "bytes": weights.stat().st_size, "sha256": file_sha256(weights)}  # fmt: skip
        write_json_atomic(tmp / "model_card.json", full)
    return full


@locks_output
def run_pretraining(
    out: Path,
    cfg: Radar2LidarConfig,
    *,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Simulate, prepare and train into `out`; returns the model card (also in out/<preset>)."""
    from radar2lidar.simulation.api import simulate
    from radar2lidar.training.trainer import train

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg.save(out / "config.yaml")
    sim = cfg.simulation
    mixed = cfg.training.map_render_share > 0
    timer = StageTimer(4 if mixed else 3, log)
    towns = town_dirs(out / "simulation", sim.towns)
    sessions = timer(
        f"simulate {sim.towns} towns x {sim.sessions} sessions",
        lambda: [
            simulate(sim.model_copy(update={"seed": sim.seed + k}), town, progress=progress)
            for k, town in enumerate(towns)
        ],
    )
    prepared = timer(
        "prepare",
        lambda: [
            prepare_all(cfg, town_sessions, prep, progress)
            for town_sessions, prep in zip(
                sessions, town_dirs(out / "prepared", sim.towns), strict=True
            )
        ],
    )
    paths = [p for town in prepared for p in town]
    worlds = [k for k, town in enumerate(prepared) for _ in town]
    renders = None
    if mixed:
        renders = timer("map renders", lambda: _map_renders(cfg, out, prepared))
    members = cfg.model.members
    run = timer(
        "train joint" + (f" ({members} members, one after another)" if members > 1 else ""),
        lambda: train(
            cfg,
            paths,
            out / "run",
            resume=True,
            progress=progress,
            worlds=worlds,
            map_renders=renders,
        ),
    )
    card = {
        "preset": cfg.preset,
        "command": _command(cfg, out),
        "trained_on": f"{sim.towns} simulated towns (seeds {sim.seed}-{sim.seed + sim.towns - 1})"
        f" x {sim.sessions} sessions, {sum(_frames(p) for p in paths)} frames; nothing real",
        "timings_s": timer.timings,
    }
    write_json_atomic(out / "timings.json", timer.timings)
    return export_for_inference(run, out / cfg.preset, card)


def _command(cfg: Radar2LidarConfig, out: Path) -> str:
    """The command that reproduces the run: the preset, and the saved config where it differs."""
    from radar2lidar.config import load_config

    command = f"radar2lidar pretrain --preset {cfg.preset} --out {out}"
    if cfg != load_config(cfg.preset, environ={}):
        command += f" --config {out / 'config.yaml'}"
    return command


def _map_renders(cfg: Radar2LidarConfig, out: Path, prepared: list[list[Path]]) -> list[Path]:
    """Every town's prepared sessions in the map's render, in the order of `prepared`."""
    from radar2lidar.pipelines.geometry_places import map_renders

    sim = cfg.simulation
    simulated = town_dirs(out / "simulation", sim.towns)
    rendered = town_dirs(out / "map_renders", sim.towns)
    paths = []
    for k, sessions in enumerate(prepared):
        town = cfg.model_copy(update={"simulation": sim.model_copy(update={"seed": sim.seed + k})})
        paths += map_renders(town, simulated[k], sessions, rendered[k])
    return paths


def _frames(path: Path) -> int:
    from radar2lidar.preprocessing.store import load_prepared

    return len(load_prepared(path))
