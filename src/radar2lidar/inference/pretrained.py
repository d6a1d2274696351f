"""The shipped pretrained joint model: the default wherever a command is given no checkpoint.

It lives in the package (`radar2lidar/pretrained/sim2real`), made by `radar2lidar pretrain` from
simulated towns only, with a model card holding the weights' SHA-256, checked before each use
so that a damaged install fails with a clear error instead of giving quietly wrong results.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from radar2lidar.errors import DatasetError

PRETRAINED = "sim2real"
MODEL_CARD = "model_card.json"


def pretrained_dir(name: str = PRETRAINED) -> Path:
    return Path(__file__).resolve().parent.parent / "pretrained" / name


def model_card(run: Path) -> dict[str, Any]:
    """The card of an exported model, after checking its weights against the recorded digest."""
    path = Path(run) / MODEL_CARD
    try:
        card = json.loads(path.read_text())
        weights = Path(run) / card["weights"]
        digest = hashlib.sha256(weights.read_bytes()).hexdigest()
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise DatasetError(path, f"unreadable pretrained model ({e}); reinstall radar2lidar") from e
    if digest != card.get("sha256"):
        raise DatasetError(
            weights,
            f"SHA-256 {digest[:16]}... differs from the model card's; reinstall radar2lidar",
        )
    return card


def joint_run(
    checkpoint: Path | None,
    grid: tuple[int, int] | None = None,
    log: Callable[[str], None] = print,
) -> Path | None:
    """`checkpoint` if given, else the shipped model, checked and announced through `log`.

    With `grid` (rings, sectors) of the data at hand, a shipped model made for another polar
    grid is left out (None), with a note, rather than failing the whole command.
    """
    if checkpoint is not None:
        return Path(checkpoint)
    from radar2lidar.model.checkpoint import read_run_config

    run = pretrained_dir()
    card = model_card(run)
    rep = read_run_config(run).representation
    if grid is not None and (rep.rings, rep.sectors) != tuple(grid):
        log(
            f"the shipped pretrained model is for {rep.rings}x{rep.sectors} polar images, the "
            f"data holds {grid[0]}x{grid[1]}: Joint is left out (pass --checkpoint)"
        )
        return None
    log(
        f"no --checkpoint given: Joint uses the shipped pretrained model '{PRETRAINED}' "
        f"(sha256 {card['sha256'][:12]}, trained on {card['trained_on']})"
    )
    return run
