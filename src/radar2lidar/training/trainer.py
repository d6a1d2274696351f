"""The training loop: joint triplet learning (paper Sec. 3.3) or a DiSCO single-sensor baseline.

Deterministic on CPU: each epoch's tuples come from a generator seeded by (seed, epoch), and a
checkpoint after every epoch holds weights, Adam moments, scheduler and RNG state, so `resume`
continues a run exactly where its last finished epoch left it. Under torchrun the same loop
trains data-parallel (`training.distributed`); without it nothing changes.
"""

from __future__ import annotations

import copy
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from radar2lidar.config import ModelConfig, Radar2LidarConfig, RadarAugmentConfig
from radar2lidar.device import autocast, setup
from radar2lidar.errors import ConfigError, DatasetError
from radar2lidar.io_utils import output_lock, write_csv_atomic, write_json_atomic
from radar2lidar.model.checkpoint import (
    CONFIG_NAME,
    MODEL_FILE,
    checkpoint_epoch,
    latest_checkpoint,
    load_training_state,
    load_weights,
    read_run_config,
    save_checkpoint,
    save_ensemble_checkpoint,
)
from radar2lidar.model.losses import (
    batch_hard_joint_loss,
    joint_triplet_loss,
    quadruplet_loss,
    transformation_loss,
)
from radar2lidar.model.network import PlaceNetwork
from radar2lidar.preprocessing.store import load_prepared
from radar2lidar.training import distributed
from radar2lidar.training.augmentation import augment_radar, batch_generator
from radar2lidar.training.averaging import WeightAverage
from radar2lidar.training.distributed import Ranks
from radar2lidar.training.memory import SignatureMemory
from radar2lidar.training.sampling import TupleSampler
from radar2lidar.training.sync_batchnorm import synchronise_batchnorm

RUN_INFO = "run.json"
MAP_RENDER = "map_render"  # a tuple key: [n, 4] bool, which roles' lidar images are map renders
WORLD_APART = 1e7  # metres between the frames of different worlds: never positives


@dataclass
class TrainingData:
    """All training frames, concatenated; images stay uint8 until a batch needs them."""

    radar: torch.Tensor  # uint8 [N, R, S], 0..255
    lidar: torch.Tensor  # uint8 [N, R, S], 0/1
    poses: list[np.ndarray]
    sources: list[dict[str, Any]]
    lidar_map_render: torch.Tensor | None = None  # uint8 [N, R, S]: `lidar`'s frames, map render

    @cached_property
    def xy(self) -> torch.Tensor:
        """Positions of all frames, float64 [N, 2], on the images' device."""
        return torch.as_tensor(np.concatenate(self.poses)[:, :2], device=self.radar.device)

    def batch(
        self,
        idx: np.ndarray,
        modality: str,
        augment: tuple[RadarAugmentConfig, torch.Generator] | None = None,
        rows: np.ndarray | None = None,
        map_render: np.ndarray | None = None,
    ) -> torch.Tensor:
        """Float images of frames `idx`, or of its `rows` only (a distributed rank's share).

        `augment` (settings, generator) draws radar artefacts, for all of `idx` before `rows`
        are taken, so that an image's artefacts do not depend on how the batch is split.
        `map_render` (bool, one per `idx`) picks the lidar images taken from the map render.
        """
        if rows is not None and augment is None:
            map_render = None if map_render is None else map_render[rows]
            idx, rows = idx[rows], None
        i = torch.as_tensor(idx, device=self.radar.device)
        if modality == "lidar":
            if map_render is None or self.lidar_map_render is None:
                return self.lidar[i].float()
            pick = torch.as_tensor(map_render, device=i.device)[:, None, None]
            return torch.where(pick, self.lidar_map_render[i], self.lidar[i]).float()
        radar = self.radar[i].float().div_(255.0)
        if augment is None:
            return radar
        radar = augment_radar(radar, *augment)
        return radar if rows is None else radar[torch.as_tensor(rows, device=radar.device)]

    def place_masks(
        self, idx: np.ndarray, positive_radius: float, negative_radius: float
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """[N, N] masks of frame pairs within positive_radius, and beyond negative_radius."""
        xy = self.xy[torch.as_tensor(idx, device=self.xy.device)]
        d = torch.cdist(xy, xy)
        return d <= positive_radius, d > negative_radius


def _in_world(poses: np.ndarray, world: int) -> np.ndarray:
    """A copy of `poses` moved `world` x WORLD_APART metres along x."""
    out = np.array(poses, np.float64)
    out[:, 0] += world * WORLD_APART
    return out


def load_training_data(
    paths: Sequence[Path],
    device: torch.device,
    worlds: Sequence[int] | None = None,
    map_renders: Sequence[Path] | None = None,
) -> TrainingData:
    """Load prepared sequences; they must share one representation config.

    `worlds` gives each sequence the place it was recorded in (default: all in one). Sequences
    of different worlds, such as separate simulated towns, are set WORLD_APART metres apart,
    so their frames are only ever negatives of each other. `map_renders`, one per sequence,
    hold the same frames' lidar images in the map's render (`geometry_places.map_renders`).
    """
    if not paths:
        raise ConfigError("no training data: pass at least one prepared .npz with --train")
    seqs = [load_prepared(p) for p in paths]
    worlds = [0] * len(seqs) if worlds is None else list(worlds)
    if len(worlds) != len(seqs):
        raise ConfigError(f"{len(worlds)} worlds given for {len(seqs)} training sequences")
    ref = seqs[0].config.digest()
    for p, s in zip(paths, seqs, strict=True):
        if s.config.digest() != ref:
            raise DatasetError(p, f"prepared with other representation settings than {paths[0]}")
    renders, render_digests = None, [None] * len(seqs)
    if map_renders is not None:
        renders, render_digests = _map_renders(seqs, paths, map_renders)
    return TrainingData(
        radar=torch.from_numpy(np.concatenate([s.radar_sc for s in seqs])).to(device),
        lidar=torch.from_numpy(np.concatenate([s.lidar_sc for s in seqs])).to(device),
        poses=[_in_world(s.poses, w) for s, w in zip(seqs, worlds, strict=True)],
        sources=[
            {
                "path": str(p),
                "frames": len(s),
                "config_hash": s.config.digest(),
                "content": s.content_digest(),
                "world": w,
                "map_render_digest": d,
            }
            for p, s, w, d in zip(paths, seqs, worlds, render_digests, strict=True)
        ],
        lidar_map_render=None if renders is None else torch.from_numpy(renders).to(device),
    )


def _map_renders(
    seqs: list, paths: Sequence[Path], renders: Sequence[Path]
) -> tuple[np.ndarray, list[str]]:
    """The map renders' lidar images, checked to hold the sequences' frames in order, and
    the digest of what each was rendered from."""
    if len(renders) != len(seqs):
        raise ConfigError(f"{len(renders)} map renders given for {len(seqs)} training sequences")
    images, digests = [], []
    for path, seq, render_path in zip(paths, seqs, renders, strict=True):
        render = load_prepared(render_path)
        if len(render) != len(seq) or not np.array_equal(render.timestamps, seq.timestamps):
            raise DatasetError(render_path, f"does not hold the frames of {path}")
        images.append(render.lidar_sc)
        digests.append(render.source_digest)  # the settings and session it was rendered from
    return np.concatenate(images), digests


def tuple_loss(
    net: torch.nn.Module,
    data: TrainingData,
    t: dict[str, np.ndarray],
    cfg: Radar2LidarConfig,
    generator: torch.Generator | None = None,
    ranks: Ranks | None = None,
    memory: SignatureMemory | None = None,
) -> torch.Tensor:
    """The loss of one batch of tuples for the configured method, variant and mining.

    `net` is a PlaceNetwork, or one wrapped in DistributedDataParallel. With a `generator` and
    radar augmentation enabled, radar images get their artefacts drawn. With `ranks`, `t` is
    the whole batch and this process computes its share of the loss: the mean of the ranks'
    shares is the whole batch's loss, so DDP's averaged gradient is the whole batch's.
    With a `memory` (batch-hard mining only), its frames are negatives too, and it takes in the
    batch's signatures afterwards.
    """
    tc = cfg.training
    augment = None
    if generator is not None and tc.radar_augment.enabled:
        augment = (tc.radar_augment, generator)
    roles = ("anchor", "positive", "negative") + (() if tc.method == "joint" else ("other",))
    batch = len(t["anchor"])
    idx = np.concatenate([t[r] for r in roles])
    render = t[MAP_RENDER][:, : len(roles)].T.reshape(-1) if MAP_RENDER in t else None
    own = None if ranks is None else distributed.shard_rows(batch, len(roles), ranks)
    if tc.method == "joint":
        radar = data.batch(idx, "radar", augment, own)
        lidar = data.batch(idx, "lidar", rows=own, map_render=render)
        with autocast(radar.device, tc.precision):
            sig_r, sig_l = net(radar, lidar)
        if tc.mining == "batch-hard":
            anchors = None
            if ranks is not None:  # this rank's anchors, mined against the whole batch
                anchors = slice(ranks.rank * len(sig_r), (ranks.rank + 1) * len(sig_r))
                sig_r, sig_l = distributed.gather(torch.stack([sig_r, sig_l], 1)).unbind(1)
                idx = idx[distributed.gathered_rows(batch, len(roles), ranks)]
            pos, neg = data.place_masks(idx, tc.positive_radius, tc.negative_radius)
            stored = None
            if memory is not None:
                radius = tc.memory_negative_radius or tc.negative_radius
                stored = memory.negatives(data.xy, idx, radius)
            loss = batch_hard_joint_loss(sig_r, sig_l, pos, neg, tc.margin, anchors, stored)
            if memory is not None:
                memory.push(sig_r, sig_l, idx)
            if ranks is not None:
                loss = loss * ranks.world  # DDP averages: the shares' sum is the batch's loss
        else:
            thirds = zip(sig_r.chunk(3), sig_l.chunk(3), strict=True)
            anchor, positive, negative = ({"radar": r, "lidar": li} for r, li in thirds)
            loss = joint_triplet_loss(anchor, positive, negative, margin=tc.margin)
        if cfg.model.variant == "separate-transform":
            loss = loss + cfg.model.transform_loss_weight * transformation_loss(sig_r, sig_l)
        return loss
    modality = "radar" if tc.method == "disco-radar" else "lidar"
    images = data.batch(idx, modality, augment if modality == "radar" else None, own, render)
    with autocast(images.device, tc.precision):
        sig_r, sig_l = net(**{modality: images})
        a, p, n, o = (sig_r if modality == "radar" else sig_l).chunk(4)
    return quadruplet_loss(a, p, n, o, tc.disco_margins)


def recalibrate_batchnorm(
    net: torch.nn.Module,
    data: TrainingData,
    tuples: dict[str, np.ndarray],
    cfg: Radar2LidarConfig,
    ranks: Ranks | None = None,
) -> None:
    """Re-estimate BatchNorm running statistics as a plain average over training batches.

    Momentum-averaged statistics lag the weights; after a short run (the cpu preset's few
    hundred steps) eval-mode outputs then differ from training-mode ones and retrieval
    suffers. Training-mode forward passes never read these buffers, so this changes
    inference only and keeps resumed runs exact.
    """
    bns = [m for m in net.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    batch = cfg.training.batch_size
    count = min(cfg.training.bn_recalibration_batches, len(tuples["anchor"]) // batch)
    if not bns or count == 0:
        return
    momenta = [m.momentum for m in bns]
    for m in bns:
        m.reset_running_stats()
        m.momentum = None  # cumulative average
    net.train()
    with torch.no_grad():
        for b in range(count):
            sl = slice(b * batch, (b + 1) * batch)
            tuple_loss(net, data, {k: v[sl] for k, v in tuples.items()}, cfg, ranks=ranks)
    for m, momentum in zip(bns, momenta, strict=True):
        m.momentum = momentum


def _check_resumable(out: Path, cfg: Radar2LidarConfig, sources: list[dict[str, Any]]) -> None:
    saved = read_run_config(out)
    for section in ("model", "training"):
        # none changes the result of finished epochs
        free = {"epochs", "num_threads", *ModelConfig.USE_ONLY}
        old = getattr(saved, section).model_dump(exclude=free)
        new = getattr(cfg, section).model_dump(exclude=free)
        diff = sorted(k for k in new if old.get(k) != new[k])
        if diff:
            raise ConfigError(
                f"{out / CONFIG_NAME}: cannot resume with changed {section} settings {diff}; "
                "only training.epochs and training.num_threads may change"
            )
    info_path = out / RUN_INFO
    if info_path.is_file():
        old_sources = json.loads(info_path.read_text()).get("sources", [])

        def key(ss: list[dict[str, Any]]) -> list[tuple]:
            return [(s.get("content"), s.get("world", 0), s.get("map_render_digest")) for s in ss]

        if key(old_sources) != key(sources):
            raise ConfigError(f"{info_path}: cannot resume on different training data")


def train(
    cfg: Radar2LidarConfig,
    train_paths: Sequence[Path],
    out: Path,
    *,
    resume: bool = False,
    progress: bool = True,
    worlds: Sequence[int] | None = None,
    map_renders: Sequence[Path] | None = None,
) -> Path:
    """Train into run directory `out` (checkpoints, config.yaml, metrics.csv, loss_curve.png).

    `worlds` and `map_renders`: the place each training sequence was recorded in, and its
    frames in the map's render (see `load_training_data`); `training.map_render_share` > 0
    needs the renders.
    Started by torchrun, every process trains its share of each batch (`training.distributed`)
    and only rank 0 writes `out`, holding its lock.
    """
    if cfg.training.map_render_share > 0 and map_renders is None:
        raise ConfigError(
            "training.map_render_share > 0 needs the map renders of the training worlds: "
            "`radar2lidar pretrain` builds them, `train` cannot"
        )
    if cfg.model.members > 1:
        return _train_members(
            cfg,
            train_paths,
            Path(out),
            resume=resume,
            progress=progress,
            worlds=worlds,
            map_renders=map_renders,
        )
    args = (cfg, [Path(p) for p in train_paths], Path(out), resume, progress, worlds, map_renders)
    with distributed.process_group() as ranks:
        if ranks is not None and not ranks.main:
            return _train(*args, ranks)
        with output_lock(out):
            return _train(*args, ranks)


def member_runs(cfg: Radar2LidarConfig, out: Path) -> list[Path]:
    """Where an ensemble run trains its members: out/members/seed_S, one per seed."""
    seeds = range(cfg.training.seed, cfg.training.seed + cfg.model.members)
    return [Path(out) / "members" / f"seed_{s}" for s in seeds]


def _train_members(
    cfg: Radar2LidarConfig, train_paths: Sequence[Path], out: Path, **options: Any
) -> Path:
    """`model.members` ordinary runs of seeds training.seed, + 1, ..., one after another, each
    with training.num_threads (every core by default: as fast as side by side on a core each),
    then joined into `out`'s checkpoint (`model.ensemble`). Each member is the run its seed
    gives alone, and resumes as one."""
    runs = member_runs(cfg, out)
    with distributed.process_group() as ranks:  # one group for every member
        for k, run in enumerate(runs):
            member = cfg.model_copy(
                update={
                    "model": cfg.model.model_copy(update={"members": 1}),
                    "training": cfg.training.model_copy(update={"seed": cfg.training.seed + k}),
                }
            )
            train(member, train_paths, run, **options)
        if ranks is not None and not ranks.main:
            return out
        with output_lock(out):
            save_ensemble_checkpoint(out, runs, cfg)
    return out


def _train(
    cfg: Radar2LidarConfig,
    train_paths: list[Path],
    out: Path,
    resume: bool,
    progress: bool,
    worlds: Sequence[int] | None,
    map_renders: Sequence[Path] | None,
    ranks: Ranks | None,
) -> Path:
    tc = cfg.training
    main = ranks is None or ranks.main
    if ranks is not None:
        distributed.check_batch(tc.batch_size, ranks)
    device = setup(tc.seed, tc.num_threads, None if ranks is None else ranks.device)
    data = load_training_data(train_paths, device, worlds, map_renders)
    sampler = TupleSampler(data.poses, tc)
    net = PlaceNetwork(cfg.model, tc.method).to(device)
    if ranks is not None:
        synchronise_batchnorm(net, device)
    optimizer = torch.optim.Adam(net.parameters(), lr=tc.lr)
    scheduler = torch.optim.lr_scheduler.ExponentialLR(optimizer, gamma=tc.lr_decay)
    start, history, average = 0, [], None
    ckpt = latest_checkpoint(out)
    if ranks is not None:
        distributed.agreed_epoch(checkpoint_epoch(ckpt), ranks, out)
    if ckpt is not None:
        if not resume:
            raise ConfigError(
                f"{out} already holds a training run; pass --resume to continue it "
                "or choose another --out"
            )
        _check_resumable(out, cfg, data.sources)
        state = load_training_state(ckpt, net, optimizer, scheduler)
        start, history = state["epoch"], state["history"]
        if state.get("averaged_steps"):
            averaged = copy.deepcopy(net)
            load_weights(ckpt / MODEL_FILE, averaged)
            average = WeightAverage(averaged, state["averaged_steps"])
    model = net if ranks is None else distributed.wrap(net, ranks)
    if main:
        out.mkdir(parents=True, exist_ok=True)
        cfg.save(out / CONFIG_NAME)
        info: dict[str, Any] = {"sources": data.sources, "device": str(device)}
        if ranks is not None:
            info["processes"] = ranks.world
        write_json_atomic(out / RUN_INFO, info)
    batch = tc.batch_size
    steps = max(1, tc.triplets_per_epoch // batch)
    memory = SignatureMemory(tc.memory_frames) if tc.memory_frames else None
    for epoch in range(start, tc.epochs):
        epoch_memory = memory if epoch >= tc.memory_start_epoch else None
        if epoch_memory is not None:
            epoch_memory.clear()  # an epoch depends on itself only: resuming stays exact
        tuples = sampler.sample(steps * batch, np.random.default_rng([tc.seed, epoch]))
        if data.lidar_map_render is not None:  # its own stream: share 0 draws nothing
            draw = np.random.default_rng([tc.seed, epoch, 1]).random((steps * batch, 4))
            tuples[MAP_RENDER] = draw < tc.map_render_share
        model.train()
        bar = tqdm(
            range(steps), desc=f"epoch {epoch + 1}/{tc.epochs}", disable=not (progress and main)
        )
        t0 = time.perf_counter()
        for step in bar:
            sl = slice(step * batch, (step + 1) * batch)
            generator = batch_generator(device, tc.seed, epoch, step)
            batch_tuples = {k: v[sl] for k, v in tuples.items()}
            loss = tuple_loss(model, data, batch_tuples, cfg, generator, ranks, epoch_memory)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            if tc.average_from_epoch and epoch + 1 >= tc.average_from_epoch:
                average = average or WeightAverage(net)
                average.update(net)
            value = float(loss.detach())
            if ranks is not None:
                value = distributed.mean_over_ranks(value, ranks)
            bar.set_postfix(loss=f"{value:.4f}")
            history.append(
                {
                    "epoch": epoch + 1,
                    "step": epoch * steps + step + 1,
                    "loss": value,
                    "lr": optimizer.param_groups[0]["lr"],
                    "seconds": round(time.perf_counter() - t0, 3),
                }
            )
        scheduler.step()
        recalibrate_batchnorm(model, data, tuples, cfg, ranks)
        averaged = None if average is None else average.network(net)
        if averaged is not None:
            recalibrate_batchnorm(averaged, data, tuples, cfg, ranks)
        if main:
            steps_averaged = 0 if average is None else average.steps
            save_checkpoint(
                out, epoch + 1, net, optimizer, scheduler, cfg, history, averaged, steps_averaged
            )
            write_csv_atomic(out / "metrics.csv", history)
    if history and main:
        from radar2lidar.plotting.training import plot_loss

        write_csv_atomic(out / "metrics.csv", history)  # again: a resumed run may lack it
        plot_loss(out / "loss_curve.png", history)
    return out
