"""The run's model as the weights averaged over the later epochs' steps (training.averaging)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file
from training_util import tiny_config, write_prepared_sessions

from radar2lidar.errors import ConfigError
from radar2lidar.model.checkpoint import MODEL_FILE, TRAINING_WEIGHTS_FILE, latest_checkpoint
from radar2lidar.training.averaging import WeightAverage
from radar2lidar.training.trainer import train


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> list[Path]:
    return write_prepared_sessions(tmp_path_factory.mktemp("data"), frames_per_session=40)


def test_the_average_is_the_uniform_mean_of_the_steps_and_leaves_the_network_alone():
    net = torch.nn.Linear(2, 1)
    average = None
    for value in (1.0, 2.0, 6.0):
        with torch.no_grad():
            net.weight.fill_(value)
        average = average or WeightAverage(net)
        average.update(net)
    averaged = average.network(net)
    assert average.steps == 3
    assert torch.equal(averaged.weight, torch.full((1, 2), 3.0))
    assert torch.equal(net.weight, torch.full((1, 2), 6.0))


def _tensors(run: Path, name: str) -> dict[str, torch.Tensor]:
    return load_file(str(latest_checkpoint(run) / name))


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_averaging_keeps_the_trajectory_and_resumes_exactly(data, tmp_path):
    averaging = tiny_config("joint", "training.epochs=3", "training.average_from_epoch=2")
    straight = train(averaging, data, tmp_path / "a", progress=False)
    plain = train(tiny_config("joint", "training.epochs=3"), data, tmp_path / "p", progress=False)
    model, last_step = _tensors(straight, MODEL_FILE), _tensors(straight, TRAINING_WEIGHTS_FILE)
    assert _same(last_step, _tensors(plain, MODEL_FILE))  # the same steps, the same draws
    assert not _same(model, last_step)
    state = json.loads((latest_checkpoint(straight) / "state.json").read_text())
    assert state["averaged_steps"] == 4  # epochs 2 and 3, two steps each

    two = tiny_config("joint", "training.epochs=2", "training.average_from_epoch=2")
    train(two, data, tmp_path / "b", progress=False)  # stopped with the average under way
    resumed = train(averaging, data, tmp_path / "b", resume=True, progress=False)
    assert _same(_tensors(resumed, MODEL_FILE), model)
    assert _same(_tensors(resumed, TRAINING_WEIGHTS_FILE), last_step)


def test_an_average_past_the_last_epoch_is_refused():
    with pytest.raises(ConfigError, match="average_from_epoch"):
        tiny_config("joint", "training.average_from_epoch=3")
