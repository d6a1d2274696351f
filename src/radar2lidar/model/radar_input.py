"""The radar branch's fixed first step: what of a radar image the network gets to see.

A min-max stretched radar image carries its range-dependent background (receiver noise floor,
near-range skirt, speckle) and lets its single brightest cell set the scale; the simulator
renders both less like a real Navtech than it renders the returns. 'ring_floor' removes them the
same way for simulated and real scans, inside the network, so that no command can forget it.
Off by default: its recipe was rejected on simulation (docs/benchmarks.md, the seventh recipe).
"""

from __future__ import annotations

import torch

from radar2lidar.vocabulary import RADAR_INPUTS

SCALE_QUANTILE = 0.99  # the image's scale: robust to a few saturated cells or one streak


def remove_ring_floor(images: torch.Tensor) -> torch.Tensor:
    """[B, 1, R, S] (or [B, R, S]) radar images -> the same shape in [0, 1]: each ring's median
    over sectors subtracted and clipped at 0, then divided by the image's 99th percentile."""
    floor = images.median(dim=-1, keepdim=True).values  # an ordered-statistic CFAR's floor
    x = (images - floor).clamp_min(0.0)
    flat = x.flatten(start_dim=1)
    scale = torch.quantile(flat, SCALE_QUANTILE, dim=1)
    scale = torch.where(scale > 0, scale, flat.amax(dim=1))  # sparse images: fall back to the max
    scale = scale.clamp_min(1e-6).view(-1, *([1] * (images.dim() - 1)))
    return (x / scale).clamp(0.0, 1.0)


def radar_input(images: torch.Tensor, mode: str) -> torch.Tensor:
    """Radar images as `model.radar_input` says the radar branch sees them."""
    if mode == "ring_floor":
        return remove_ring_floor(images)
    if mode != "as_prepared":
        raise ValueError(f"unknown radar input {mode!r}; choose one of {RADAR_INPUTS}")
    return images
