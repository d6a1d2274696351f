"""Data-parallel training over processes that torchrun starts (DistributedDataParallel).

A run started by `torchrun --nproc-per-node N -m radar2lidar train ...` trains one model on N
processes (ranks), NCCL between GPUs, gloo between CPUs. It computes what one process computes
on the whole batch, up to float rounding:
- every rank draws the same tuples (the sampler is seeded by seed and epoch) and keeps its own
  contiguous slice of each batch's tuples (`shard_rows`): the shard depends on the rank alone;
- batch-hard mining compares each rank's anchors with the signatures of the whole batch
  (`gather`, a differentiable all_gather), and each rank's loss is scaled so that DDP's
  gradient average is the whole batch's gradient;
- BatchNorm statistics span all ranks (`sync_batchnorm.synchronise_batchnorm`);
- only rank 0 writes the run folder; every rank reads it to resume.
Without torchrun (WORLD_SIZE unset or 1) nothing here runs and training is unchanged.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch
import torch.distributed as dist
from torch import nn

from radar2lidar.errors import ConfigError
from radar2lidar.training.collectives import all_gather


@dataclass(frozen=True)
class Ranks:
    """This process's place in the group and the device it trains on."""

    rank: int
    world: int
    device: torch.device

    @property
    def main(self) -> bool:
        return self.rank == 0


def _world_size() -> int:
    return int(os.environ.get("WORLD_SIZE", "1"))


def main_process() -> bool:
    """Whether this process prints: rank 0 of a torchrun launch, or a plain run."""
    return int(os.environ.get("RANK", "0")) == 0


@contextlib.contextmanager
def process_group() -> Iterator[Ranks | None]:
    """The process group for the duration of a run: None for a plain single-process run.

    Joins the group torchrun describes in the environment (RANK, WORLD_SIZE, LOCAL_RANK,
    MASTER_ADDR/PORT) and leaves it afterwards; a group the caller set up is used and kept.
    """
    owned = not dist.is_initialized()
    if owned and _world_size() <= 1:
        yield None
        return
    cuda = torch.cuda.is_available()
    device = torch.device("cpu")
    if cuda:
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
        torch.cuda.set_device(device)
    if owned:
        dist.init_process_group("nccl" if cuda else "gloo")
    try:
        if dist.get_world_size() <= 1:
            yield None
        else:
            yield Ranks(dist.get_rank(), dist.get_world_size(), device)
    finally:
        if owned:
            dist.destroy_process_group()


def check_batch(batch_size: int, ranks: Ranks) -> None:
    if batch_size % ranks.world:
        raise ConfigError(
            f"training.batch_size={batch_size} does not split evenly over {ranks.world} "
            "processes; the batch size is the whole batch, summed over all processes"
        )


def shard_rows(batch: int, parts: int, ranks: Ranks) -> np.ndarray:
    """Rows of this rank's tuples in a batch laid out as `parts` blocks of `batch` rows
    (anchors, positives, negatives...): its own contiguous slice of every block."""
    share = batch // ranks.world
    own = np.arange(ranks.rank * share, (ranks.rank + 1) * share)
    return np.concatenate([own + p * batch for p in range(parts)])


def gathered_rows(batch: int, parts: int, ranks: Ranks) -> np.ndarray:
    """The batch rows in the order `gather` returns them: rank 0's rows, then rank 1's..."""
    every = [Ranks(r, ranks.world, ranks.device) for r in range(ranks.world)]
    return np.concatenate([shard_rows(batch, parts, r) for r in every])


def gather(x: torch.Tensor) -> torch.Tensor:
    """All ranks' `x` concatenated in rank order; gradients flow back to every rank.

    Gather everything a loss needs in one call: autograd may run the backward passes of two
    independent gathers in a different order on different ranks, and gloo then pairs one
    rank's radar gradients with another's lidar ones (measured: wrong gradients, no error).
    """
    return all_gather(x)


def mean_over_ranks(value: float, ranks: Ranks) -> float:
    """The mean of a scalar over ranks (each rank's loss share -> the whole batch's loss)."""
    t = torch.tensor([value], dtype=torch.float64, device=ranks.device)
    dist.all_reduce(t)
    return float(t) / ranks.world


def agreed_epoch(epoch: int, ranks: Ranks, out: object) -> None:
    """Stop every rank alike unless all of them see the same latest checkpoint in `out`."""
    t = torch.tensor([epoch, -epoch], dtype=torch.int64, device=ranks.device)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    if int(t[0]) != -int(t[1]):
        raise ConfigError(
            f"{out}: the processes see different checkpoints (epochs {-int(t[1])} to "
            f"{int(t[0])}); a distributed run's --out must be on a filesystem every node shares"
        )


def wrap(net: nn.Module, ranks: Ranks) -> nn.Module:
    """`net` in DistributedDataParallel, which averages gradients over ranks in backward.

    DDP gets a process group of its own: it all-reduces gradient buckets as they become ready,
    and on the default group those could pair up with synchronised BatchNorm's backward
    reduces in another order on another rank.
    """
    ids = [ranks.device.index] if ranks.device.type == "cuda" else None
    return nn.parallel.DistributedDataParallel(net, device_ids=ids, process_group=dist.new_group())
