"""Two gloo processes on CPU, each with half of every batch, train the weights one process
trains on the whole batch, resume in the distributed form, and only rank 0 writes the run.

The workers run `train` as torchrun would start it (RANK, WORLD_SIZE, MASTER_ADDR/PORT in the
environment); torch.multiprocessing forks them, so they inherit the imported modules instead of
importing torch again (12 s instead of 41 s on the loaded 2-core VM), and the test can watch what
each one writes.
"""

from __future__ import annotations

import json
import os
import runpy
import socket
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp
from safetensors.torch import load_file
from training_util import tiny_config, write_prepared_sessions

from radar2lidar.errors import ConfigError
from radar2lidar.model.checkpoint import CHECKPOINTS, MODEL_FILE, STATE_FILE
from radar2lidar.model.network import PlaceNetwork
from radar2lidar.training.distributed import Ranks, check_batch, gathered_rows, shard_rows
from radar2lidar.training.trainer import TrainingData, train

# batch-hard mining over the whole batch, radar augmentation, two epochs of two steps; width 4.
RECIPE = ("joint", "training.mining=batch-hard", "training.radar_augment.enabled=true")
# The network runs in float64 here. In float32, max-pooling binary lidar images meets near-ties
# that any other summation order (gloo's, synchronised BatchNorm's) breaks the other way, which
# routes gradients elsewhere: measured 2.5 % of the largest gradient after one step. In float64
# (signature and loss included) both runs agree to about 1e-9, so the tolerance can
# stay far below one Adam step (lr 1e-3).
ATOL, RTOL = 1e-5, 1e-4


def _float64_network() -> None:
    """PlaceNetwork weights and training images in float64, in this process."""
    init, batch = PlaceNetwork.__init__, TrainingData.batch
    if getattr(init, "float64", False):
        return

    def init64(self, *args, **kwargs) -> None:
        init(self, *args, **kwargs)
        self.double()

    init64.float64 = True
    PlaceNetwork.__init__ = init64
    TrainingData.batch = lambda *args, **kwargs: batch(*args, **kwargs).double()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _forbid_writes(root: Path) -> None:
    """Make any file opened for writing, folder made or rename under `root` fail."""
    root_s = str(root.resolve())

    def under(path: object) -> bool:
        return isinstance(path, str | Path) and os.path.abspath(path).startswith(root_s)

    def hook(event: str, args: tuple) -> None:
        writes = event == "open" and (
            (isinstance(args[1], str) and any(c in args[1] for c in "wax+"))
            or (isinstance(args[2], int) and args[2] & (os.O_WRONLY | os.O_RDWR | os.O_CREAT))
        )
        if (writes or event in ("os.mkdir", "os.rename", "os.remove")) and under(args[0]):
            raise PermissionError(f"rank 1 wrote {args[0]}")

    sys.addaudithook(hook)


def _worker(
    rank: int, data: list[Path], out: Path, ports: tuple[int, int], recipe: tuple[str, ...]
) -> None:
    os.environ.update(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE="2", MASTER_ADDR="127.0.0.1")
    _float64_network()
    if rank:
        _forbid_writes(out)
    for epochs, port in zip((1, 2), ports, strict=True):  # one epoch, then resume to two
        os.environ["MASTER_PORT"] = str(port)
        cfg = tiny_config(*recipe, f"training.epochs={epochs}")
        train(cfg, data, out, resume=epochs > 1, progress=False)


def _weights(run: Path, epoch: int) -> dict[str, torch.Tensor]:
    return load_file(str(run / CHECKPOINTS / f"epoch_{epoch:04d}" / MODEL_FILE))


def _history(run: Path) -> list[dict]:
    return json.loads((run / CHECKPOINTS / "epoch_0002" / STATE_FILE).read_text())["history"]


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> list[Path]:
    return write_prepared_sessions(tmp_path_factory.mktemp("data"), frames_per_session=40)


@pytest.mark.parametrize(
    "recipe",
    [RECIPE, (*RECIPE, "training.memory_frames=16")],  # the memory: in the resumed epoch
    ids=["batch-hard", "memory"],
)
def test_two_gloo_processes_train_the_single_process_weights(data, tmp_path, monkeypatch, recipe):
    monkeypatch.setattr(PlaceNetwork, "__init__", PlaceNetwork.__init__)  # undone afterwards
    monkeypatch.setattr(TrainingData, "batch", TrainingData.batch)
    _float64_network()
    one = train(tiny_config(*recipe), data, tmp_path / "one", progress=False)
    two = tmp_path / "two"
    mp.start_processes(
        _worker,
        args=(data, two, (_free_port(), _free_port()), recipe),
        nprocs=2,
        start_method="fork",
    )
    for epoch in (1, 2):  # after 2 steps, and after 2 more from the resumed checkpoint
        ref, got = _weights(one, epoch), _weights(two, epoch)
        assert ref.keys() == got.keys()
        for k in ref:
            torch.testing.assert_close(got[k], ref[k], atol=ATOL, rtol=RTOL, msg=k)
    losses = [[h["loss"] for h in _history(run)] for run in (one, two)]
    assert len(losses[1]) == 4 and losses[1] == pytest.approx(losses[0], rel=1e-6)
    steps = _weights(one, 1), _weights(one, 2)  # the last 2 steps moved weights far more
    assert max(float((steps[1][k] - steps[0][k]).abs().max()) for k in steps[0]) > 100 * ATOL
    assert sorted(p.name for p in two.iterdir()) == sorted(p.name for p in one.iterdir())


def test_shards_partition_every_batch():
    ranks = [Ranks(r, 4, torch.device("cpu")) for r in range(4)]
    rows = [shard_rows(8, 3, r) for r in ranks]
    assert sorted(np.concatenate(rows).tolist()) == list(range(24))
    assert rows[1].tolist() == [2, 3, 10, 11, 18, 19]  # its anchors, positives, negatives
    assert np.array_equal(gathered_rows(8, 3, ranks[2]), np.concatenate(rows))
    with pytest.raises(ConfigError, match="batch_size=6"):
        check_batch(6, ranks[0])


def test_python_dash_m_runs_the_cli(capsys, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["radar2lidar", "--help"])
    with pytest.raises(SystemExit) as exit_info:
        runpy.run_module("radar2lidar", run_name="__main__", alter_sys=False)
    assert exit_info.value.code == 0
    assert "train" in capsys.readouterr().out
