"""The U-Net's size and FLOPs, and the yaw invariance of its FFT signature."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from radar2lidar.model.signature import fft_signature
from radar2lidar.model.unet import (
    CircularConv3x3,
    UNet,
    conv_flops_per_image,
    count_parameters,
    wrap_sectors,
)


def test_paper_width_has_about_4_3m_parameters():
    n = count_parameters(UNet(64))
    print(f"U-Net parameters at width 64: {n:,}")
    assert abs(n - 4.3e6) / 4.3e6 < 0.02


def test_shapes_and_bad_size():
    net = UNet(4).eval()
    assert net(torch.rand(3, 1, 40, 120)).shape == (3, 1, 40, 120)
    with pytest.raises(ValueError, match="multiple of 8"):
        net(torch.rand(1, 1, 40, 121))


@pytest.mark.parametrize("width", [4, 64])
def test_analytic_flops_match_counted_convs(width):
    net = UNet(width)
    counted = []

    def hook(mod: nn.Conv2d, _inp, out):
        k = mod.kernel_size[0] * mod.kernel_size[1]
        counted.append(2 * mod.in_channels * mod.out_channels * k * out.shape[-2] * out.shape[-1])

    for m in net.modules():
        if isinstance(m, nn.Conv2d):
            m.register_forward_hook(hook)
    with torch.no_grad():
        net(torch.rand(1, 1, 40, 120))
    assert sum(counted) == conv_flops_per_image(width)


def _sig(net: UNet, x: torch.Tensor) -> torch.Tensor:
    with torch.no_grad():
        return fft_signature(net(x))


def test_signature_shape_and_fft_shift_invariance():
    emb = torch.rand(2, 1, 40, 120)
    sig = fft_signature(emb)
    assert sig.shape == (2, 1024) and sig.dtype == torch.float32
    for shift in (1, 7, 61):
        torch.testing.assert_close(fft_signature(torch.roll(emb, shift, -1)), sig)


def _trained_like_net(circular: bool) -> UNet:
    torch.manual_seed(0)
    net = UNet(8, circular)
    # Non-trivial BN statistics, as after training.
    net.train()
    with torch.no_grad():
        net(torch.rand(8, 1, 40, 120))
    return net.eval()


@pytest.mark.parametrize("shift", [8, 16, 56, -24])
def test_signature_exact_for_whole_pooling_strides(shift):
    net = _trained_like_net(circular=True)
    x = torch.rand(2, 1, 40, 120)
    a, b = _sig(net, x), _sig(net, torch.roll(x, shift, -1))
    torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-5 * float(a.abs().max()))


# Measured (random images, width 8, seeded BN statistics): shifts by non-multiples of 8 sectors
# move the signature by about 1.1 % of the distance between two different images (0 for shifts
# of 4 here). Stated tolerance: 5 %. docs/bench_model.md reports it for trained weights.
SUBSTRIDE_TOLERANCE = 0.05


@pytest.mark.parametrize("shift", [1, 3, 4, 13])
def test_signature_close_for_other_shifts(shift):
    net = _trained_like_net(circular=True)
    x, y = torch.rand(4, 1, 40, 120), torch.rand(4, 1, 40, 120)
    a = _sig(net, x)
    moved = (_sig(net, torch.roll(x, shift, -1)) - a).norm(dim=1)
    apart = (_sig(net, y) - a).norm(dim=1)
    ratio = float((moved / apart).max())
    print(f"shift {shift}: shift/place distance ratio {ratio:.4f}")
    assert ratio < SUBSTRIDE_TOLERANCE


def test_zero_padding_breaks_exact_invariance():
    """The published zero padding is not exactly yaw invariant, which is why we pad circularly."""
    net = _trained_like_net(circular=False)
    x = torch.rand(2, 1, 40, 120)
    a, b = _sig(net, x), _sig(net, torch.roll(x, 8, -1))
    assert float((a - b).norm() / a.norm()) > 1e-4


def test_both_circular_conv_paths_match_circular_padding():
    """The training path (padded copy) and the inference path (edge correction) are one conv."""
    torch.manual_seed(0)
    conv = CircularConv3x3(3, 5, circular=True)
    x = torch.rand(2, 3, 8, 16)
    ref = torch.nn.functional.conv2d(
        torch.nn.functional.pad(x, (1, 1, 0, 0), mode="circular"), conv.weight, padding=(1, 0)
    )
    with torch.no_grad():
        inference = conv(x)
    training = conv(x)
    assert training.requires_grad and not inference.requires_grad
    torch.testing.assert_close(training.detach(), ref.detach())
    torch.testing.assert_close(inference, ref.detach())
    zero = CircularConv3x3(3, 5, circular=False)
    with torch.no_grad():
        zero.weight.copy_(conv.weight)
        assert not torch.allclose(zero(x), inference)  # the edges differ without the wrap


@pytest.mark.parametrize("n", [1, 2])
def test_wrap_sectors_gradient_is_circular_padding_gradient(n):
    x = torch.randn(2, 3, 4, 7, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: wrap_sectors(t, n), (x,))
    grad = torch.randn(2, 3, 4, 7 + 2 * n, dtype=torch.float64)
    (ours,) = torch.autograd.grad(wrap_sectors(x, n), x, grad)
    (ref,) = torch.autograd.grad(F.pad(x, (n, n, 0, 0), mode="circular"), x, grad)
    assert torch.allclose(ours, ref)
    assert torch.equal(wrap_sectors(x, n), F.pad(x, (n, n, 0, 0), mode="circular"))
