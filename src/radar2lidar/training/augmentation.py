"""Radar scan-context augmentation: real-radar artefacts drawn onto simulated training images.

Real Navtech scan contexts differ from simulated ones in ways the simulator does not model yet
(the cross-modal realism issue): bright streaks along single azimuths, returns smeared in range
and azimuth, clutter from objects the lidar map does not hold, surfaces the lidar sees and the
radar barely does, and a receiver gain that varies from sweep to sweep. Drawing these onto the
radar images during training keeps a model from relying on a radar-lidar likeness that real data
lacks. Every draw comes from the generator passed in, so a batch's augmentation depends only on
its seed and resumed runs stay exact. Images keep the [0, 1] range of min-max normalised radar.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from radar2lidar.config import RadarAugmentConfig


def batch_generator(device: torch.device, *seed: int) -> torch.Generator:
    """A generator on `device` seeded by a tuple of integers (seed, epoch, step)."""
    state = int(np.random.SeedSequence(list(seed)).generate_state(1)[0])
    return torch.Generator(device=device).manual_seed(state)


def _uniform(shape: tuple[int, ...], g: torch.Generator, device: torch.device) -> torch.Tensor:
    return torch.rand(shape, generator=g, device=device)


def _per_image(x: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    return values.view(-1, *([1] * (x.dim() - 1)))


def _spread(x: torch.Tensor) -> torch.Tensor:
    """Each cell's brightest neighbour, one cell in range and sector (sectors wrap around)."""
    padded = F.pad(x[:, None], (1, 1, 0, 0), mode="circular")
    return F.max_pool2d(padded, 3, stride=1, padding=(1, 0))[:, 0]


def augment_radar(
    images: torch.Tensor, cfg: RadarAugmentConfig, g: torch.Generator
) -> torch.Tensor:
    """[B, R, S] radar images in [0, 1] -> augmented copies, each image drawn on its own."""
    b, rings, sectors = images.shape
    dev = images.device
    x = images.clone()

    def chance(p: float) -> torch.Tensor:
        return _per_image(x, _uniform((b,), g, dev) < p)

    # weak surfaces: a random share of the returns vanish
    keep = _uniform(x.shape, g, dev) >= _per_image(x, _uniform((b,), g, dev) * cfg.dropout)
    x = x * keep
    # returns spread wider in range and azimuth than the lidar's cells
    x = torch.where(chance(cfg.spread), torch.maximum(x, 0.7 * _spread(x)), x)
    # clutter: returns from cars, poles and multipath that the lidar map does not hold
    share = _per_image(x, _uniform((b,), g, dev) * cfg.clutter)
    clutter = (_uniform(x.shape, g, dev) < share) * (0.2 + 0.8 * _uniform(x.shape, g, dev))
    x = torch.maximum(x, clutter)
    # bright full-range streaks along single azimuths (interference, saturation)
    rate = torch.full((b, sectors), cfg.streaks / sectors, device=dev)
    streak = torch.bernoulli(rate, generator=g)[:, None, :]  # [B, 1, S]
    level = 0.3 + 0.7 * _uniform((b, rings, sectors), g, dev)
    x = torch.maximum(x, streak * level)
    # one blanked block of sectors (a vehicle beside the radar)
    start = (_uniform((b, 1), g, dev) * sectors).long()
    width = (5 + _uniform((b, 1), g, dev) * 25).long()
    offset = (torch.arange(sectors, device=dev)[None] - start) % sectors
    blocked = (offset < width)[:, None, :] & chance(cfg.occlusion)
    x = x.masked_fill(blocked, 0.0)
    # receiver gain and response curve vary from sweep to sweep
    gain = torch.exp(cfg.gain_sigma * torch.randn((b,), generator=g, device=dev))
    gamma = torch.exp(cfg.gain_sigma * torch.randn((b,), generator=g, device=dev))
    x = (x * _per_image(x, gain)).clamp(0.0, 1.0) ** _per_image(x, gamma)
    peak = x.amax(dim=(1, 2), keepdim=True)
    return torch.where(peak > 0, x / peak.clamp_min(1e-12), x)  # min-max normalised again
