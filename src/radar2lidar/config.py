"""One pydantic configuration for the whole pipeline, with presets, YAML files and overrides.

Precedence, lowest first: preset -> YAML file -> environment (RADAR2LIDAR__SECTION__FIELD=value)
-> command-line `--set section.field=value`. Every output directory records the config it used.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from radar2lidar.errors import ConfigError
from radar2lidar.io_utils import write_text_atomic
from radar2lidar.vocabulary import (
    RADAR_INPUTS,
    SIGNATURE_NORMS,
    TASKS,
    TRAINING_METHODS,
    VARIANTS,
)

ENV_PREFIX = "RADAR2LIDAR__"


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class RepresentationConfig(Section):
    """Submaps and scan-context images (paper Sec. 3.1-3.2); shared by both sensors."""

    rings: int = Field(40, gt=0, description="radial bins of the polar image")
    sectors: int = Field(120, gt=0, description="angular bins of the polar image")
    max_range: float = Field(80.0, gt=0, description="metres covered by the polar image")
    lidar_min_points: int = Field(3, ge=1, description="voxel points that make a lidar cell 1")
    blank_rings: int = Field(0, ge=0, description="innermost rings zeroed (ego-vehicle clutter)")
    voxel_size: float = Field(0.5, gt=0, description="submap voxel size, metres")
    height_band: tuple[float, float] = Field(
        (-1.5, 3.0), description="kept lidar heights, metres relative to the radar plane"
    )
    submap_max_distance: float = Field(80.0, gt=0, description="Algorithm 1 r_max, metres")
    submap_max_yaw_deg: float = Field(90.0, gt=0, description="Algorithm 1 theta_max, degrees")
    submap_min_motion: float = Field(0.2, ge=0, description="skip lidar scans closer than this")
    radar_normalise: Literal["minmax", "none"] = Field(
        "minmax", description="stretch each radar image to [0, 1] ('minmax') or keep raw power"
    )

    def digest(self) -> str:
        """Stable hash of the fields that change prepared data, to detect stale outputs."""
        blob = json.dumps(self.model_dump(mode="json"), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


class SimulationConfig(Section):
    world: Literal["town", "map"] = "town"
    sessions: int = Field(2, ge=1)
    towns: int = Field(
        1, ge=1, description="towns `pretrain` simulates, seeds seed, seed + 1, ... (town world)"
    )
    seed: int = 0
    town_kind: Literal["grid", "old_town", "suburb", "industrial", "campus", "mixed"] = Field(
        "grid", description="procedural town kind; 'mixed': the kind cycles with the seed"
    )
    layout: Literal["mulran", "oxford", "boreas", "rosbag1", "rosbag2"] = "mulran"
    route_length: float = Field(2000.0, gt=0, description="town route length, metres")
    speed: float = Field(10.0, gt=0, description="mean driving speed, m/s")
    radar_rate_hz: float = Field(4.0, gt=0)
    lidar_rate_hz: float = Field(10.0, gt=0)
    lidar_model: Literal["hdl32", "os1-64"] = "hdl32"
    lidar_columns: int | None = Field(None, description="override the lidar preset's columns")
    weather: Literal["clear", "fog", "rain"] = "clear"
    weather_from_session: int = Field(1, ge=0, description="sessions from this index get weather")
    radar_sub_rays: int = Field(5, ge=1, description="rays cast per radar azimuth")
    radar_model: Literal["calibrated", "original", "stress"] = Field(
        "calibrated",
        description="'calibrated': against real Navtech scans at their poses in the real Oxford "
        "map (range skirt, weaker streaks and ghosts; docs/benchmarks.md); 'original': before it; "
        "'stress': calibrated, with every randomised parameter beyond the randomisation's ranges "
        "(a radar no training meets, for checking transfer on simulation)",
    )
    radar_randomise: bool = Field(
        False,
        description="each session draws its radar's parameters from simulation.radar."
        "RANDOMISED_RANGES (domain randomisation)",
    )
    radar_echo_range: float | None = Field(
        None, gt=0, description="metres of simulated radar echoes; beyond, noise only (None: all)"
    )
    max_frames: int | None = Field(None, gt=0, description="cap radar frames per session")
    stride: int = Field(1, ge=1, description="use every k-th pose of a pose file")
    map_height_median: float = Field(6.0, gt=0, description="obstacle height, metres (map world)")
    map_height_sigma: float = Field(0.6, ge=0, description="log-normal spread of map heights")
    map_vegetation_share: float = Field(0.3, ge=0, le=1, description="map regions that are trees")
    map_parking: float = Field(
        0.0,
        ge=0,
        le=1,
        description="share of the kerb slots beside each map drive that hold a car the map does "
        "not (another day's cars); 0: the map is the world",
    )


class ModelConfig(Section):
    """The shared U-Net and its FFT signature (paper Sec. 3.2)."""

    # how the model is used, not what its weights are: a run may change it without retraining
    USE_ONLY: ClassVar[frozenset[str]] = frozenset({"rerank_candidates"})

    def weights_settings(self) -> dict[str, Any]:
        """The settings that shape the weights (all but USE_ONLY)."""
        return self.model_dump(mode="json", exclude=set(self.USE_ONLY))

    base_channels: int = Field(64, gt=0, description="encoder widths are 1x, 2x, 4x this")
    circular_padding: bool = Field(True, description="pad the sector axis circularly, not zeros")
    variant: Literal[VARIANTS] = "shared"
    signature_size: int = Field(32, gt=0, description="side of the low-frequency FFT crop")
    signature_norm: Literal[SIGNATURE_NORMS] = Field(
        "raw",
        description="the crop as is, or 'unit': its DC term zero and unit length, in training "
        "and at inference (the re-rank's invariance to the embedding's level and scale)",
    )
    transform_loss_weight: float = Field(0.2, ge=0, description="weight of L2 (Fig. 4C)")
    radar_input: Literal[RADAR_INPUTS] = Field(
        "as_prepared",
        description="what the radar branch sees: the prepared image, or 'ring_floor' (each "
        "ring's median removed, scaled by the 99th percentile)",
    )
    members: int = Field(
        1,
        ge=1,
        description="networks trained apart (seeds training.seed, + 1, ...) and used as one: "
        "their signatures side by side, their embeddings stacked along the rings "
        "(model.ensemble)",
    )
    rerank_candidates: int = Field(
        100,
        gt=0,
        description="signature neighbours Joint + re-rank re-ranks with this model, where "
        "evaluation.rerank_candidates is unset (100 chosen on simulation: "
        "benchmarks/rerank_candidates.py)",
    )


class RadarAugmentConfig(Section):
    """Training-time artefacts for radar scan contexts: those that real Navtech scans show and
    simulated ones lack (bright azimuth streaks, spread returns, clutter the lidar map does not
    hold, weak or occluded surfaces, sweep-to-sweep gain). Each is drawn per image."""

    enabled: bool = Field(False, description="augment radar images during training")
    gain_sigma: float = Field(0.3, ge=0, description="log-normal spread of gain and gamma")
    streaks: float = Field(1.5, ge=0, description="mean number of bright azimuth streaks")
    spread: float = Field(0.5, ge=0, le=1, description="chance returns are smeared by one cell")
    clutter: float = Field(0.02, ge=0, le=1, description="largest share of spurious cells")
    dropout: float = Field(0.3, ge=0, le=1, description="largest share of returns removed")
    occlusion: float = Field(0.3, ge=0, le=1, description="chance of one blanked sector block")


class TrainingConfig(Section):
    method: Literal[TRAINING_METHODS] = "joint"
    mining: Literal["paper", "batch-hard"] = Field(
        "paper",
        description="joint loss: the paper's sampled triplets, or the hardest positive and "
        "negative among all radar and lidar frames of the batch",
    )
    radar_augment: RadarAugmentConfig = RadarAugmentConfig()
    precision: Literal["float32", "bfloat16"] = Field(
        "float32", description="training forward pass: float32, or bfloat16 mixed precision"
    )
    lr: float = Field(1e-3, gt=0)
    lr_decay: float = Field(0.9, gt=0, le=1, description="exponential decay per epoch")
    batch_size: int = Field(16, gt=0)
    epochs: int = Field(6, gt=0)
    average_from_epoch: int = Field(
        0,
        ge=0,
        description="the run's model: the weights after every step from this epoch (counted "
        "from 1) on, averaged (0: the last step's; training.averaging)",
    )
    triplets_per_epoch: int = Field(8000, gt=0)
    margin: float = Field(1.0, gt=0, description="triplet margin m")
    disco_margins: tuple[float, float] = Field((0.5, 0.2), description="quadruplet margins")
    positive_radius: float = Field(1.5, gt=0, description="metres")
    negative_radius: float = Field(5.0, gt=0, description="metres")
    hard_negative_fraction: float = Field(0.25, ge=0, le=1)
    hard_negative_window: int = Field(50, ge=1, description="frames either side")
    seed: int = 0
    num_threads: int | None = Field(None, description="torch CPU threads; None = all cores")
    bn_recalibration_batches: int = Field(
        16, ge=0, description="batches re-estimating BatchNorm statistics after each epoch"
    )
    memory_frames: int = Field(
        0,
        ge=0,
        description="batch-hard mining: signatures of this many recent frames kept as extra "
        "negatives (a cross-batch memory; 0: the batch alone; both recipes tried with it lost "
        "on simulation, docs/benchmarks.md)",
    )
    memory_start_epoch: int = Field(
        1, ge=0, description="first epoch (0-based) whose mining uses the memory"
    )
    memory_negative_radius: float | None = Field(
        None,
        gt=0,
        description="metres: remembered frames this far from the anchor are negatives "
        "(None: training.negative_radius)",
    )
    map_render_share: float = Field(
        0.0,
        ge=0,
        le=1,
        description="share of lidar training images drawn as the map render of their world "
        "(what `database` builds from a lidar map) instead of the simulated submap; "
        "`pretrain` builds the renders",
    )

    @model_validator(mode="after")
    def _memory_needs_batch_hard(self) -> TrainingConfig:
        if self.memory_frames and (self.method != "joint" or self.mining != "batch-hard"):
            raise ValueError(
                "training.memory_frames needs training.method=joint and training.mining=batch-hard"
            )
        return self

    @model_validator(mode="after")
    def _average_within_training(self) -> TrainingConfig:
        if self.average_from_epoch > self.epochs:
            raise ValueError(
                f"training.average_from_epoch={self.average_from_epoch} is past the last epoch "
                f"(training.epochs={self.epochs})"
            )
        return self


class EvaluationConfig(Section):
    distance_threshold: float = Field(3.0, gt=0, description="metres for a true match")
    index: Literal["auto", "flat", "ivf", "hnsw"] = Field(
        "auto", description="FAISS index; auto chooses it by database size (evaluation.ann)"
    )
    max_n: int = Field(25, gt=0, description="recall@N for N = 1..max_n")
    loop_exclusion_frames: int = Field(50, ge=0, description="recent frames ignored in loops")
    sc_candidate_fraction: float = Field(
        0.01, gt=0, le=1, description="ring-key candidates of the paper's Scan Context row"
    )
    rerank_candidates: int | None = Field(
        None,
        gt=0,
        description="Joint + re-rank: signature neighbours re-ranked by embeddings (unset: the "
        "Joint model's own model.rerank_candidates)",
    )
    exhaustive_candidates: int = Field(
        50,
        gt=0,
        description="Joint + exhaustive re-rank: its coarse stage's best, shift-searched in full "
        "(chosen on simulation: benchmarks/exhaustive_rerank.py)",
    )
    rerank_scan_context_weight: float = Field(
        0.25,
        ge=0,
        description="both re-rankings order their candidates by the embeddings' distance plus "
        "this times Scan Context's (0: embeddings only; chosen on simulation: "
        "benchmarks/rerank_scan_context.py)",
    )
    density_neighbours: int = Field(
        10,
        ge=0,
        description="Joint + re-rank: divide each shortlisted place's signature distance by its "
        "mean distance to this many nearest other places (0: off; evaluation.density; chosen "
        "on simulation: benchmarks/shortlist_density.py)",
    )
    density_exponent: float = Field(
        0.5, gt=0, description="the power of that mean distance the distance is divided by"
    )
    density_pool: int = Field(
        1000,
        gt=0,
        description="signature neighbours put in that scaled order before the re-rank takes its "
        "first evaluation.rerank_candidates (an ensemble's: the pool each member re-orders, "
        "evaluation.member_shortlist)",
    )
    recall_distances: tuple[float, ...] = Field(
        (1.0, 3.0, 5.0, 10.0), description="metres: recall@1 is also reported at each of these"
    )
    tasks: tuple[Literal[tuple(TASKS)], ...] = Field(
        tuple(TASKS), min_length=1, description="query->database tasks to run"
    )
    backend: Literal["faiss", "kdtree", "numpy"] = Field(
        "faiss", description="nearest-neighbour search: FAISS, scipy KD-tree, or numpy brute force"
    )
    index_probes: int | None = Field(
        None,
        gt=0,
        description="IVF-PQ cells probed per query where index auto chooses it (over 50,000 "
        "places); None: every cell (chosen on simulation: benchmarks/index_probes.py)",
    )
    ivf_nlist: int | None = Field(None, gt=0, description="IVF cells; None = sqrt(database)")
    ivf_nprobe: int = Field(8, gt=0, description="IVF cells visited per query")
    hnsw_m: int = Field(32, gt=1, description="HNSW graph degree")
    hnsw_ef_search: int = Field(64, gt=0, description="HNSW search breadth")
    full_matrix_max_pairs: int = Field(
        25_000_000, gt=0, description="above this many query-database pairs PR is streamed top-k"
    )
    pr_top_k: int = Field(
        1000, gt=0, description="pairs kept per query by the streamed PR (memory ~ queries x k)"
    )
    sweep_distances: tuple[float, ...] = Field(
        (1, 2, 3, 4, 5, 6, 7, 8, 9, 10), description="metres, recall@1 against d (Fig. 4A)"
    )
    sweep_margins: tuple[float, ...] = Field((0.5, 1.0, 1.5, 2.0), description="Fig. 4B")

    def rerank_length(self, model: ModelConfig | None = None) -> int:
        """How many signature neighbours Joint + re-rank re-ranks: this section's number, else
        the Joint model's own (a model is judged at the length it was chosen with)."""
        return self.rerank_candidates or (model or ModelConfig()).rerank_candidates


class Radar2LidarConfig(Section):
    preset: str = "paper"
    representation: RepresentationConfig = RepresentationConfig()
    simulation: SimulationConfig = SimulationConfig()
    model: ModelConfig = ModelConfig()
    training: TrainingConfig = TrainingConfig()
    evaluation: EvaluationConfig = EvaluationConfig()

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False)

    def save(self, path: str | Path) -> None:
        write_text_atomic(path, self.to_yaml())


# Presets differ only where the published settings cannot run on 2 CPU cores in minutes.
PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    "cpu": {
        # width 8, 150 steps: recall@1 0.95 on unseen real-map places (docs/benchmarks.md)
        "model": {"base_channels": 8},
        # batch-hard: demo R2L 53.2 -> 70.9 (re-ranked 98.2 -> 99.3) at the same 150 steps
        # (benchmarks/training_recipes.py)
        "training": {
            "epochs": 3,
            "triplets_per_epoch": 800,
            "batch_size": 16,
            "lr_decay": 0.8,
            "mining": "batch-hard",
        },
        "simulation": {
            "route_length": 1500.0,
            "lidar_rate_hz": 4.0,
            "lidar_columns": 720,
            "radar_sub_rays": 3,
            "radar_echo_range": 100.0,
        },
    },
}


def _deep_update(base: dict[str, Any], new: Mapping[str, Any]) -> dict[str, Any]:
    for key, value in new.items():
        if isinstance(value, Mapping) and isinstance(base.get(key), dict):
            _deep_update(base[key], value)
        else:
            base[key] = value
    return base


# The shipped pretrained model's recipe (`radar2lidar pretrain`): the cpu preset's simulator and
# batch-hard mining, six towns of every kind (seeds 200-205, which no other command simulates;
# the demo's is 0) with randomised radars, a wider model, radar augmentation against the
# sim-to-real gap. Simulated Oxford re-drive among 10,000 wrong places: 83.0 -> 97.5 % (the four
# grid towns before; docs/benchmarks.md). Since 2026-12-25 the signature is trained without the
# embedding's level and scale (`signature_norm`, its margin scaled to match; the twelfth
# recipe), and since the same day it is two seeds as one model (`members`), re-ranking 50
# candidates, not 100 (both by rules written first, docs/benchmarks.md). float32: on CPUs
# without native bfloat16 (AMD EPYC VMs) bfloat16 is emulated and several times slower.
PRESETS["sim2real"] = _deep_update(
    json.loads(json.dumps(PRESETS["cpu"])),
    {
        "simulation": {
            "towns": 6,
            "sessions": 2,
            "seed": 200,
            "town_kind": "mixed",
            "radar_randomise": True,
        },
        "model": {
            "base_channels": 16,
            "signature_norm": "unit",
            "members": 2,
            "rerank_candidates": 50,
        },
        "training": {
            "margin": 0.02,
            "radar_augment": {"enabled": True},
            "precision": "float32",
            "epochs": 10,
            "triplets_per_epoch": 3200,
            "lr_decay": 0.85,
        },
    },
)


def _set_dotted(tree: dict[str, Any], dotted: str, value: Any) -> None:
    *parents, leaf = dotted.split(".")
    node = tree
    for p in parents:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise ConfigError(f"override {dotted!r}: {p!r} is set to a value, not a section")
    node[leaf] = value


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """['training.epochs=3', ...] -> nested dict; values are parsed as YAML scalars/lists."""
    tree: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"override {item!r} is not of the form section.field=value")
        key, raw = item.split("=", 1)
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError as e:
            problem = f"override {item!r}: the value is not a YAML scalar or list ({e})"
            raise ConfigError(problem) from e
        _set_dotted(tree, key.strip(), value)
    return tree


def env_overrides(environ: Mapping[str, str] | None = None) -> dict[str, Any]:
    environ = os.environ if environ is None else environ
    items = [
        k[len(ENV_PREFIX) :].lower().replace("__", ".") + "=" + v
        for k, v in environ.items()
        if k.startswith(ENV_PREFIX)
    ]
    return parse_overrides(items)


def load_config(
    preset: str = "paper",
    path: str | Path | None = None,
    overrides: Sequence[str] = (),
    environ: Mapping[str, str] | None = None,
) -> Radar2LidarConfig:
    """Build a config from a preset, an optional YAML file, the environment and overrides."""
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
    tree: dict[str, Any] = _deep_update({"preset": preset}, json.loads(json.dumps(PRESETS[preset])))
    if path is not None:
        path = Path(path)
        try:
            loaded = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError, UnicodeDecodeError) as e:
            raise ConfigError(f"{path}: cannot read config: {e}") from e
        if not isinstance(loaded, dict):
            raise ConfigError(f"{path}: a config file must hold a mapping of sections")
        _deep_update(tree, loaded)
    _deep_update(tree, env_overrides(environ))
    _deep_update(tree, parse_overrides(overrides))
    try:
        return Radar2LidarConfig.model_validate(tree)
    except ValidationError as e:
        where = f"{path}: " if path else ""
        raise ConfigError(f"{where}invalid configuration:\n{e}") from e
