"""Tuples obey the distance rules, include hard negatives, and are seeded."""

from __future__ import annotations

import numpy as np
import pytest
from training_util import synthetic_sessions

from radar2lidar.config import TrainingConfig
from radar2lidar.training.sampling import TupleSampler


@pytest.fixture(scope="module")
def poses():
    return [s.poses for s in synthetic_sessions(frames_per_session=150, sessions=3)]


def test_distance_rules(poses):
    cfg = TrainingConfig()
    sampler = TupleSampler(poses, cfg)
    t = sampler.sample(3000, np.random.default_rng(0))
    xy = np.concatenate(poses)[:, :2]

    def dist(a, b):
        return np.linalg.norm(xy[t[a]] - xy[t[b]], axis=1)

    assert (t["positive"] != t["anchor"]).all()
    assert (dist("anchor", "positive") <= cfg.positive_radius).all()
    assert (dist("anchor", "negative") > cfg.negative_radius).all()
    for ref in ("anchor", "positive", "negative"):
        assert (dist("other", ref) > cfg.negative_radius).all()
    # positives cross sessions (150 frames per session)
    assert (t["positive"] // 150 != t["anchor"] // 150).mean() > 0.3


def test_hard_negatives_fraction(poses):
    cfg = TrainingConfig(hard_negative_fraction=0.25, hard_negative_window=20)
    t = TupleSampler(poses, cfg).sample(4000, np.random.default_rng(1))
    gap = np.abs(t["negative"] - t["anchor"])
    same = t["negative"] // 150 == t["anchor"] // 150
    near = (same & (gap <= 20)).mean()
    # a quarter asked for, plus the few random negatives that land in the window by chance
    assert 0.2 < near < 0.35
    none = TupleSampler(poses, TrainingConfig(hard_negative_fraction=0.0))
    t0 = none.sample(4000, np.random.default_rng(1))
    assert (np.abs(t0["negative"] - t0["anchor"]) <= 20).mean() < 0.1


def test_seeded(poses):
    s = TupleSampler(poses, TrainingConfig())
    a, b = s.sample(100, np.random.default_rng(5)), s.sample(100, np.random.default_rng(5))
    c = s.sample(100, np.random.default_rng(6))
    assert all((a[k] == b[k]).all() for k in a)
    assert not (a["anchor"] == c["anchor"]).all()


def test_no_revisits_is_a_clear_error():
    straight = np.stack([np.arange(50) * 3.0, np.zeros(50), np.zeros(50)], 1)
    with pytest.raises(ValueError, match="revisits"):
        TupleSampler([straight], TrainingConfig())
