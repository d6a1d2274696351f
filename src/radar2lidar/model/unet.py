"""The U-Net of the paper (Sec. 3.2): 1 x R x S polar image in, 1 x R x S embedding out.

Layout as published (DiSCO's U-Net, about 4.3 M parameters at base width 64): three encoder
double-conv blocks (1x, 2x, 4x width) each followed by 2x2 max-pooling, a 4x-width bottleneck at
R/8 x S/8, then three bilinear-upsampling decoder blocks with skip concatenations and a 1x1 conv.

With `circular=True` the sector (azimuth) axis wraps around: convolutions pad it circularly and
the upsampling interpolates across the 0/360 degree seam, so the whole network commutes with
circular shifts by multiples of 8 sectors (the total pooling stride). The ring axis is padded
with zeros. With `circular=False` the network is the published one: zero padding and bilinear
upsampling with aligned corners.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

POOL_STRIDE = 8  # three 2x2 poolings


class _WrapSectors(torch.autograd.Function):
    """torch.cat of the wrapped columns, with a backward that folds them back in place.

    Autograd's own backward of the cat and slices builds three full-size gradients (zeros, copy,
    add) per padded layer; this one copies the centre once and adds the two edge columns.
    Measured 3x faster forward+backward on [96, 16, 40, 120] (docs/benchmarks.md).
    """

    @staticmethod
    def forward(ctx, x: torch.Tensor, n: int) -> torch.Tensor:
        ctx.n = n
        return torch.cat([x[..., -n:], x, x[..., :n]], dim=-1)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor, None]:
        n = ctx.n
        grad_x = grad[..., n:-n].clone()
        grad_x[..., :n] += grad[..., -n:]
        grad_x[..., -n:] += grad[..., :n]
        return grad_x, None


def wrap_sectors(x: torch.Tensor, n: int = 1) -> torch.Tensor:
    """Circular padding of the sector axis by n columns each side.

    A concatenation rather than F.pad(mode="circular"): same values, measured 2.4x faster
    forward+backward (docs/benchmarks.md), and faster again with its own backward.
    """
    return _WrapSectors.apply(x, n)


class CircularConv3x3(nn.Conv2d):
    """3x3 conv padding the sector axis circularly (or with zeros) and the ring axis with zeros.

    Two exact ways to wrap the sectors, each the faster where it is used (docs/benchmarks.md):
    with gradients, convolve a padded copy (its backward is a cheap slice); without them, as in
    inference, convolve with zero padding and add the wrapped columns' share at the two edges,
    which saves a full copy of the input per layer.
    """

    def __init__(self, cin: int, cout: int, circular: bool):
        super().__init__(cin, cout, 3, padding=1, bias=False)
        self.circular = circular

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.circular:
            return super().forward(x)
        if torch.is_grad_enabled():
            return F.conv2d(wrap_sectors(x), self.weight, self.bias, padding=(1, 0))
        out = F.conv2d(x, self.weight, self.bias, padding=1)
        out[..., :1] += F.conv2d(x[..., -1:], self.weight[..., :1], padding=(1, 0))
        out[..., -1:] += F.conv2d(x[..., :1], self.weight[..., 2:], padding=(1, 0))
        return out


class DoubleConv(nn.Sequential):
    def __init__(self, cin: int, cout: int, circular: bool, mid: int | None = None):
        mid = cout if mid is None else mid
        super().__init__(
            CircularConv3x3(cin, mid, circular),
            nn.BatchNorm2d(mid),
            nn.ReLU(inplace=True),
            CircularConv3x3(mid, cout, circular),
            nn.BatchNorm2d(cout),
            nn.ReLU(inplace=True),
        )


def upsample2x(x: torch.Tensor, circular: bool) -> torch.Tensor:
    """Bilinear 2x upsampling; circular mode interpolates across the sector seam."""
    if not circular:
        return F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=True)
    # Pad one sector each side, interpolate with half-pixel centres (shift-equivariant), crop.
    x = F.interpolate(wrap_sectors(x), scale_factor=2, mode="bilinear", align_corners=False)
    return x[..., 2:-2]


class Up(nn.Module):
    def __init__(self, cin: int, cout: int, circular: bool):
        super().__init__()
        self.circular = circular
        self.conv = DoubleConv(cin, cout, circular, mid=cin // 2)

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        return self.conv(torch.cat([skip, upsample2x(x, self.circular)], dim=1))


class UNet(nn.Module):
    """Polar image [B, 1, R, S] -> embedding [B, 1, R, S]; R and S must be multiples of 8."""

    def __init__(self, base_channels: int = 64, circular: bool = True):
        super().__init__()
        c = base_channels
        self.circular = circular
        self.inc = DoubleConv(1, c, circular)
        self.down1 = DoubleConv(c, 2 * c, circular)
        self.down2 = DoubleConv(2 * c, 4 * c, circular)
        self.bottleneck = DoubleConv(4 * c, 4 * c, circular)
        self.up1 = Up(8 * c, 2 * c, circular)
        self.up2 = Up(4 * c, c, circular)
        self.up3 = Up(2 * c, c, circular)
        self.outc = nn.Conv2d(c, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        r, s = x.shape[-2:]
        if r % POOL_STRIDE or s % POOL_STRIDE:
            raise ValueError(f"image size {r}x{s} must be a multiple of {POOL_STRIDE} both ways")
        x1 = self.inc(x)
        x2 = self.down1(F.max_pool2d(x1, 2))
        x3 = self.down2(F.max_pool2d(x2, 2))
        x4 = self.bottleneck(F.max_pool2d(x3, 2))
        y = self.up1(x4, x3)
        y = self.up2(y, x2)
        y = self.up3(y, x1)
        return self.outc(y)


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def conv_flops_per_image(base_channels: int, rings: int = 40, sectors: int = 120) -> int:
    """Multiply-add FLOPs (2 per MAC) of every conv for one image, counted analytically."""
    c = base_channels
    px = rings * sectors
    # (cin, cout, kernel area, pixels) for every conv layer
    layers = [
        (1, c, 9, px), (c, c, 9, px),
        (c, 2 * c, 9, px // 4), (2 * c, 2 * c, 9, px // 4),
        (2 * c, 4 * c, 9, px // 16), (4 * c, 4 * c, 9, px // 16),
        (4 * c, 4 * c, 9, px // 64), (4 * c, 4 * c, 9, px // 64),
        (8 * c, 4 * c, 9, px // 16), (4 * c, 2 * c, 9, px // 16),
        (4 * c, 2 * c, 9, px // 4), (2 * c, c, 9, px // 4),
        (2 * c, c, 9, px), (c, c, 9, px),
        (c, 1, 1, px),
    ]  # fmt: skip
    return sum(2 * cin * cout * k * n for cin, cout, k, n in layers)
