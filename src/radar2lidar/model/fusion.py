"""Inference-only rewrites of a trained network that keep its outputs and cut memory passes.

In eval mode a BatchNorm is a fixed per-channel affine map, so it can be folded into the weights
and bias of the convolution before it. At paper width this removes about 10 % of the CPU
inference time (docs/benchmarks.md); the outputs change by float rounding only.
"""

from __future__ import annotations

import copy

import torch
from torch import nn


@torch.no_grad()
def fold_conv_batchnorm(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> None:
    """Make `conv` compute bn(conv(x)) with bn's running statistics (in place)."""
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    bias = conv.bias if conv.bias is not None else torch.zeros_like(bn.running_mean)
    conv.weight.copy_(conv.weight * scale.view(-1, 1, 1, 1))
    conv.bias = nn.Parameter((bias - bn.running_mean) * scale + bn.bias)


def fold_batchnorm(module: nn.Module) -> nn.Module:
    """An eval-mode copy of `module` with every Conv2d -> BatchNorm2d pair in a Sequential fused.

    The copy is for inference only: its BatchNorms are gone, so it cannot be trained further.
    The original is left untouched.
    """
    fused = copy.deepcopy(module).eval()
    for seq in fused.modules():
        if not isinstance(seq, nn.Sequential):
            continue
        for i in range(len(seq) - 1):
            conv, bn = seq[i], seq[i + 1]
            if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                if bn.running_mean is None or not bn.affine:
                    continue  # no fixed statistics to fold (or nothing to scale): leave it
                fold_conv_batchnorm(conv, bn)
                seq[i + 1] = nn.Identity()
    return fused
