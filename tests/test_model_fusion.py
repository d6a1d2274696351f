"""Folding BatchNorm into the convolutions: same outputs, no BatchNorm left, original untouched."""

from __future__ import annotations

import copy

import pytest
import torch
from torch import nn

from radar2lidar.config import load_config
from radar2lidar.model.fusion import fold_batchnorm
from radar2lidar.model.network import PlaceNetwork
from radar2lidar.model.unet import UNet


def _with_statistics(net: nn.Module) -> nn.Module:
    """Random affine parameters and running statistics far from the identity defaults."""
    g = torch.Generator().manual_seed(1)
    for m in net.modules():
        if isinstance(m, nn.BatchNorm2d):
            n = m.num_features
            m.weight.data = torch.rand(n, generator=g) + 0.5
            m.bias.data = torch.randn(n, generator=g)
            m.running_mean = torch.randn(n, generator=g)
            m.running_var = torch.rand(n, generator=g) * 3 + 0.1
    return net.eval()


@pytest.mark.parametrize("circular", [True, False])
def test_folded_unet_gives_the_same_embedding(circular):
    torch.manual_seed(0)
    net = _with_statistics(UNet(8, circular))
    before = {k: v.clone() for k, v in net.state_dict().items()}
    fused = fold_batchnorm(net)
    x = torch.rand(4, 1, 40, 120)
    with torch.no_grad():
        ref, out = net(x), fused(x)
    assert not any(isinstance(m, nn.BatchNorm2d) for m in fused.modules())
    assert (ref - out).abs().max() <= 1e-4 * ref.abs().max()
    # the original keeps its BatchNorms and weights
    assert all(torch.equal(before[k], v) for k, v in net.state_dict().items())
    assert any(isinstance(m, nn.BatchNorm2d) for m in net.modules())


def test_folding_uses_the_running_statistics_not_the_batch():
    """A train-mode network is folded with its running statistics, as eval mode would use."""
    torch.manual_seed(0)
    net = _with_statistics(UNet(4)).train()
    fused = fold_batchnorm(net)
    x = torch.rand(3, 1, 40, 120)
    with torch.no_grad():
        folded, eval_mode = fused(x), copy.deepcopy(net).eval()(x)
        train_mode = net(x)  # (this also moves net's running statistics)
    assert not fused.training
    assert (folded - eval_mode).abs().max() <= 1e-4 * eval_mode.abs().max()
    assert (folded - train_mode).abs().max() > 1e-2 * train_mode.abs().max()


def test_folded_separate_networks_keep_each_sensor_branch():
    cfg = load_config("cpu", environ={}).model.model_copy(update={"variant": "separate"})
    torch.manual_seed(0)
    net = _with_statistics(PlaceNetwork(cfg))
    fused = fold_batchnorm(net)
    x = torch.rand(2, 40, 120)
    with torch.no_grad():
        for modality in ("radar", "lidar"):
            ref = net.signature(x, modality)
            assert (fused.signature(x, modality) - ref).abs().max() <= 1e-4 * ref.abs().max()
        assert not torch.allclose(fused.signature(x, "radar"), fused.signature(x, "lidar"))
