"""Radar augmentation: seeded, in range, and each artefact does what its setting says."""

from __future__ import annotations

import torch

from radar2lidar.config import RadarAugmentConfig
from radar2lidar.training.augmentation import augment_radar, batch_generator

OFF = {"gain_sigma": 0.0, "streaks": 0.0, "spread": 0.0, "clutter": 0.0, "dropout": 0.0,
       "occlusion": 0.0}  # fmt: skip


def _images(b: int = 8) -> torch.Tensor:
    g = torch.Generator().manual_seed(0)
    x = (torch.rand(b, 40, 120, generator=g) < 0.05) * torch.rand(b, 40, 120, generator=g)
    x[:, 0, 0] = 1.0  # min-max normalised: each image peaks at 1
    return x


def _augment(x: torch.Tensor, seed: int = 0, **settings) -> torch.Tensor:
    cfg = RadarAugmentConfig(enabled=True, **{**OFF, **settings})
    return augment_radar(x, cfg, batch_generator(torch.device("cpu"), seed, 0, 0))


def test_seeded_in_range_and_input_untouched():
    x = _images()
    before = x.clone()
    defaults = RadarAugmentConfig().model_dump(exclude={"enabled"})
    a, same, other = (_augment(x, seed, **defaults) for seed in (0, 0, 1))
    b = _augment(x, 0)
    assert torch.equal(x, before)
    assert torch.equal(a, same) and not torch.equal(a, other)
    assert a.min() >= 0 and a.max() <= 1 and torch.allclose(a.amax(dim=(1, 2)), torch.ones(8))
    assert torch.equal(b, x)  # every artefact off: the images come back unchanged


def test_streaks_light_whole_azimuths():
    x = torch.zeros(64, 40, 120)
    x[:, 0, 0] = 1.0
    y = _augment(x, streaks=3.0)
    lit = (y[:, 1:] > 0).all(dim=1)  # [B, S] azimuths bright at every range
    assert 1.5 < lit.sum(1).float().mean() < 4.5


def test_dropout_clutter_spread_and_occlusion():
    x = _images(64)
    returns = int((x > 0).sum())
    dropped = _augment(x, dropout=1.0)
    assert 0.3 * returns < int((dropped > 0).sum()) < 0.7 * returns  # share ~U(0, 1): half
    cluttered = _augment(x, clutter=0.02)
    assert int((cluttered > 0).sum()) > returns + 0.004 * x.numel()
    spread = _augment(x, spread=1.0)
    assert int((spread > 0).sum()) > 4 * returns
    occluded = _augment(x, occlusion=1.0)
    blank = (occluded == 0).all(dim=1).sum(1)
    assert (blank >= 5).all()
