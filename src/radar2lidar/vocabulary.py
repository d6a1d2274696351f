"""The project's words, spelled once: modalities, tasks, methods, training runs and variants.

Everything that lists methods or tasks (the config's allowed values, evaluation, reports, the CLI)
reads them from here, so adding a method means adding it here and teaching one module to run it.
"""

from __future__ import annotations

from typing import Literal

MODALITIES = ("radar", "lidar")

# task -> (query modality, database modality); R2L (radar queries against the lidar-submap
# database) is the paper's main task
TASKS: dict[str, tuple[str, str]] = {
    "L2L": ("lidar", "lidar"),
    "R2R": ("radar", "radar"),
    "R2L": ("radar", "lidar"),
    "L2R": ("lidar", "radar"),
}

# evaluated methods, in the order reports list them, with their display names. Scan Context
# runs twice: as the paper runs it (top-1 among 1 % ring-key candidates) and exhaustively (every
# database frame at every shift), the stronger baseline a practitioner would run.
METHODS: dict[str, str] = {
    "scan_context": "Scan Context (paper: 1 % ring-key candidates)",
    "scan_context_exhaustive": "Scan Context (exhaustive)",
    "disco": "DiSCO",
    "joint": "Joint",
    # signature top-k re-ranked by embedding shift search (plus weighted Scan Context distance)
    "joint_rerank": "Joint + re-rank",
    # every frame by the embeddings' low-frequency correlation, its best k shift-searched in full
    "joint_exhaustive": "Joint + exhaustive re-rank",
}
RERANK_METHODS = ("joint_rerank", "joint_exhaustive")  # ranked by embedding shift search
SCAN_CONTEXT_METHODS = ("scan_context", "scan_context_exhaustive")  # no trained network

# what `train` makes: one joint run serves both sensors, a DiSCO run serves one
TRAINING_METHODS = ("joint", "disco-radar", "disco-lidar")

# architecture variants of the joint model (paper Fig. 4C)
VARIANTS = ("shared", "separate", "separate-transform")

# what the radar branch sees of a prepared radar image (model/radar_input.py)
RADAR_INPUTS = ("as_prepared", "ring_floor")
SIGNATURE_NORMS = ("raw", "unit")


def signature_method(method: str) -> str:
    """The method whose descriptors an evaluated method retrieves with first (the re-ranked
    Joint starts from Joint's signatures)."""
    return "joint" if method in RERANK_METHODS else method


def training_run(method: str, modality: str) -> str | None:
    """The training run whose network embeds `modality` for an evaluated `method` (None: the
    method needs no trained network)."""
    if signature_method(method) == "joint":
        return "joint"
    if method == "disco":
        return f"disco-{modality}"
    return None


def check_modality(modality: str) -> str:
    if modality not in MODALITIES:
        raise ValueError(f"modality must be 'radar' or 'lidar', not {modality!r}")
    return modality


# how the places of a scale study are built: simulated and prepared like a drive, or straight
# from the worlds' geometry as a map's scan contexts (`pipelines.geometry_places`)
Render = Literal["simulated", "geometry"]
