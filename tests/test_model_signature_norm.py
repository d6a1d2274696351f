"""`model.signature_norm=unit`: the signature without the embedding's level and scale, in every
path that makes one (training's, inference's, the export's matrix products), carried by a
trained run."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from training_util import tiny_config, write_prepared_sessions

from radar2lidar.config import ModelConfig
from radar2lidar.inference.embedder import load_embedder
from radar2lidar.inference.onnx_export import SignatureGraph
from radar2lidar.model.network import PlaceNetwork
from radar2lidar.model.signature import dft_signature, fft_signature, low_frequency_dft
from radar2lidar.training.trainer import train


def test_a_unit_signature_ignores_the_embeddings_level_and_scale_and_keeps_its_shape():
    e = torch.rand(3, 40, 120, dtype=torch.float64)
    unit = fft_signature(e, 32, "unit")
    torch.testing.assert_close(unit.norm(dim=1), torch.ones(3, dtype=torch.float64))
    dc = 16 * 32 + 16
    assert (unit[:, dc] == 0).all()
    torch.testing.assert_close(fft_signature(2.5 * e + 7.0, 32, "unit"), unit)
    raw = fft_signature(e, 32)
    raw[:, dc] = 0
    torch.testing.assert_close(unit, raw / raw.norm(dim=1, keepdim=True))
    assert (fft_signature(2.5 * e, 32) - 2.5 * fft_signature(e, 32)).abs().max() < 1e-9
    with pytest.raises(ValueError, match="unit"):
        fft_signature(e, 32, "l1")
    left, right = low_frequency_dft(40, 120, 32)
    torch.testing.assert_close(
        dft_signature(e, left, right, "unit"), unit.float(), atol=1e-5, rtol=0
    )


def test_the_network_makes_unit_signatures_in_every_path():
    torch.manual_seed(0)
    net = PlaceNetwork(ModelConfig(base_channels=4, signature_norm="unit")).eval()
    radar, lidar = torch.rand(3, 40, 120), (torch.rand(3, 40, 120) > 0.8).float()
    sig_radar, sig_lidar = net.signatures_joint(radar, lidar)  # the trainer's path
    torch.testing.assert_close(sig_radar, fft_signature(net.embed(radar, "radar"), 32, "unit"))
    torch.testing.assert_close(net.signature(lidar, "lidar"), sig_lidar)
    torch.testing.assert_close(sig_radar.norm(dim=1), torch.ones(3))


def test_a_trained_run_carries_it_to_the_embedder_and_its_export_graph(tmp_path):
    paths = write_prepared_sessions(tmp_path, frames_per_session=40)
    cfg = tiny_config("joint", "model.signature_norm=unit", "training.margin=0.02")
    run = train(cfg, paths, tmp_path / "run", progress=False)
    embedder = load_embedder(run, "cpu")
    assert embedder.config.model.signature_norm == "unit"
    images = np.random.default_rng(4).random((4, 40, 120), dtype=np.float32)
    for sig in (embedder.signatures(images, "radar"),
                embedder.embeddings_and_signatures(images, "lidar")[1]):  # fmt: skip
        np.testing.assert_allclose(np.linalg.norm(sig, axis=1), 1.0, atol=1e-5)
    graph = SignatureGraph(embedder, "radar")
    signature, _ = graph(torch.from_numpy(images))
    np.testing.assert_allclose(signature.detach(), embedder.signatures(images, "radar"), atol=1e-5)
