"""`model.radar_input`: the radar branch's fixed first step, in the network and every loader."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from training_util import tiny_config, write_prepared_sessions

from radar2lidar.config import ModelConfig
from radar2lidar.errors import Radar2LidarError
from radar2lidar.inference.embedder import load_embedder
from radar2lidar.inference.onnx_export import served_modalities
from radar2lidar.model.network import PlaceNetwork
from radar2lidar.model.radar_input import radar_input, remove_ring_floor
from radar2lidar.training.trainer import train


def _scene(rng: np.random.Generator) -> torch.Tensor:
    """[1, 40, 120]: a floor that falls with range, speckle on it, and 60 bright returns."""
    floor = np.linspace(0.3, 0.05, 40)[:, None]
    img = floor + 0.02 * rng.random((40, 120))
    cells = rng.choice(40 * 120, 60, replace=False)
    img.flat[cells] += 0.5 + 0.5 * rng.random(60)
    return torch.tensor(img[None], dtype=torch.float32)


def test_the_floor_goes_and_the_returns_stay():
    img = _scene(np.random.default_rng(0))
    out = remove_ring_floor(img)[0]
    returns = img[0] > 0.4
    assert out[~returns].max() < 0.05  # floor and speckle: near 0 at every range
    assert out[returns].min() > 0.35
    assert out.max() == 1.0 and out.min() == 0.0


def test_gain_and_offset_do_not_change_it():
    """A receiver gain and a flat offset (or min-max stretching) leave the result as it was."""
    img = _scene(np.random.default_rng(1))
    torch.testing.assert_close(remove_ring_floor(3.0 * img + 0.2), remove_ring_floor(img))


def test_a_few_saturated_cells_do_not_set_the_scale():
    img = _scene(np.random.default_rng(2))
    saturated = img.clone()
    saturated[0, 10, :3] = 50.0  # three cells far brighter than anything else
    out = remove_ring_floor(saturated)
    keep = torch.ones_like(img, dtype=torch.bool)
    keep[0, 10, :3] = False
    torch.testing.assert_close(out[keep], remove_ring_floor(img)[keep], atol=0.05, rtol=0)


def test_blank_and_sparse_images():
    blank = torch.zeros(2, 1, 40, 120)
    assert remove_ring_floor(blank).eq(0).all()  # nothing to stretch: stays blank
    sparse = torch.zeros(1, 40, 120)
    sparse[0, 5, 7], sparse[0, 30, 90] = 0.4, 0.2  # fewer cells than the 99th percentile needs
    out = remove_ring_floor(sparse)
    assert out[0, 5, 7] == 1.0 and out[0, 30, 90] == pytest.approx(0.5)


def test_as_prepared_is_the_image_itself_and_unknown_modes_are_refused():
    img = _scene(np.random.default_rng(3))
    assert radar_input(img, "as_prepared") is img
    with pytest.raises(ValueError, match="cfar"):
        radar_input(img, "cfar")


def test_the_network_applies_it_to_radar_only_in_every_path():
    torch.manual_seed(0)
    net = PlaceNetwork(ModelConfig(base_channels=4, radar_input="ring_floor")).eval()
    plain = PlaceNetwork(ModelConfig(base_channels=4)).eval()
    plain.load_state_dict(net.state_dict())
    radar = torch.cat([_scene(np.random.default_rng(i)) for i in range(3)])
    lidar = (torch.rand(3, 40, 120) > 0.8).float()
    sig_radar, sig_lidar = net.signatures_joint(radar, lidar)  # the trainer's path
    torch.testing.assert_close(sig_radar, plain.signature(remove_ring_floor(radar), "radar"))
    torch.testing.assert_close(sig_lidar, plain.signature(lidar, "lidar"))
    torch.testing.assert_close(net.signature(radar, "radar"), sig_radar)
    assert (net.signature(radar, "radar") - plain.signature(radar, "radar")).abs().max() > 1e-3


def test_a_trained_run_carries_it_to_the_embedder_and_export_refuses_it(tmp_path):
    paths = write_prepared_sessions(tmp_path, frames_per_session=40)
    cfg = tiny_config("joint", "model.radar_input=ring_floor")
    run = train(cfg, paths, tmp_path / "run", progress=False)
    embedder = load_embedder(run, "cpu")
    assert embedder.config.model.radar_input == "ring_floor"
    images = np.random.default_rng(4).random((4, 40, 120), dtype=np.float32)
    floorless = remove_ring_floor(torch.from_numpy(images)).numpy()
    np.testing.assert_allclose(
        embedder.signatures(images, "radar"), embedder.signatures(floorless, "lidar"), atol=1e-5
    )
    with pytest.raises(Radar2LidarError, match="ring_floor"):
        served_modalities(embedder, None)
