"""Losses against direct loop-based references, row pairing included."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from radar2lidar.model.losses import (
    batch_hard_joint_loss,
    joint_triplet_loss,
    quadruplet_loss,
    transformation_loss,
)

MODS = ("radar", "lidar")


def _random_sets(b: int = 5, d: int = 7, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    return [{m: torch.randn(b, d, generator=g) for m in MODS} for _ in range(3)]


def _joint_reference(a, p, n, margin):
    terms = []
    for ma, mp, mn in itertools.product(MODS, repeat=3):
        for i in range(len(a[ma])):
            d_ap = float(np.linalg.norm(a[ma][i] - p[mp][i]))
            d_an = float(np.linalg.norm(a[ma][i] - n[mn][i]))
            terms.append(max(0.0, margin + d_ap - d_an))
    assert len(terms) == 8 * len(a["radar"])
    return float(np.mean(terms))


@pytest.mark.parametrize("margin", [1.0, 0.3, 4.0])
def test_joint_triplet_matches_loop_reference(margin):
    a, p, n = _random_sets()
    got = float(joint_triplet_loss(a, p, n, margin))
    assert got == pytest.approx(_joint_reference(a, p, n, margin), rel=1e-5)


def test_joint_triplet_pairs_rows_only():
    """Reordering one tensor's rows must change the loss (rows are never mixed)."""
    a, p, n = _random_sets(b=6, seed=1)
    base = float(joint_triplet_loss(a, p, n, 2.0))
    perm = torch.tensor([1, 2, 3, 4, 5, 0])
    shuffled = {m: v[perm] for m, v in p.items()}
    assert float(joint_triplet_loss(a, shuffled, n, 2.0)) != pytest.approx(base)
    assert float(joint_triplet_loss(a, shuffled, n, 2.0)) == pytest.approx(
        _joint_reference(a, shuffled, n, 2.0), rel=1e-5
    )


def test_joint_triplet_gradient_finite_at_zero_distance():
    a, _, n = _random_sets()
    a = {m: v.clone().requires_grad_(True) for m, v in a.items()}
    p = {m: v.detach().clone() for m, v in a.items()}  # d(a, p) = 0 for matching modalities
    joint_triplet_loss(a, p, n, 1.0).backward()
    assert all(torch.isfinite(v.grad).all() for v in a.values())


def test_transformation_loss():
    r, li = torch.randn(4, 3), torch.randn(4, 3)
    ref = np.mean([np.linalg.norm(r[i] - li[i]) for i in range(4)])
    assert float(transformation_loss(r, li)) == pytest.approx(ref, rel=1e-6)


def test_quadruplet_matches_loop_reference():
    g = torch.Generator().manual_seed(3)
    a, p, n, o = (torch.randn(6, 4, generator=g) * 0.4 for _ in range(4))
    m1, m2 = 0.5, 0.2

    def sq(u: torch.Tensor, v: torch.Tensor) -> float:
        return float(((u - v) ** 2).sum())

    first = [max(0.0, m1 + sq(a[i], p[i]) - sq(a[i], n[i])) for i in range(6)]
    second = [max(0.0, m2 + sq(a[i], p[i]) - sq(o[i], n[i])) for i in range(6)]
    ref = np.mean(first) + np.mean(second)
    assert ref > 0
    assert float(quadruplet_loss(a, p, n, o, (m1, m2))) == pytest.approx(ref, rel=1e-5)


def _batch_hard_reference(radar, lidar, positive, negative, margin, memory=None):
    """Loop form: every anchor signature, every (positive, negative) modality, hardest pair;
    a `memory` (signatures [2, M, D], negative mask [N, M]) adds negatives of its own."""
    sig = {"radar": radar.numpy(), "lidar": lidar.numpy()}
    stored, stored_neg = (torch.zeros(2, 0, radar.shape[1]), np.zeros((len(radar), 0), bool))
    if memory is not None:
        stored, stored_neg = memory[0], np.asarray(memory[1])
    stored = {"radar": stored[0].numpy(), "lidar": stored[1].numpy()}
    n = len(radar)
    terms = []
    for ma, mp, mn in itertools.product(MODS, repeat=3):
        for i in range(n):
            pos = [
                np.linalg.norm(sig[ma][i] - sig[mp][j])
                for j in range(n)
                if positive[i, j] and not (ma == mp and i == j)
            ]
            neg = [np.linalg.norm(sig[ma][i] - sig[mn][j]) for j in range(n) if negative[i, j]]
            neg += [
                np.linalg.norm(sig[ma][i] - stored[mn][k])
                for k in range(stored_neg.shape[1])
                if stored_neg[i, k]
            ]
            if pos and neg:
                terms.append(max(0.0, margin + max(pos) - min(neg)))
    return float(np.mean(terms))


def _places(n: int = 9, seed: int = 1):
    """Frames at three places (3 each); masks from place labels, one pair left undecided."""
    place = np.repeat(np.arange(n // 3), 3)
    positive = place[:, None] == place[None, :]
    negative = ~positive
    negative[0, 3] = negative[3, 0] = False  # between the radii: neither
    g = torch.Generator().manual_seed(seed)
    radar, lidar = torch.randn(n, 6, generator=g), torch.randn(n, 6, generator=g)
    return radar, lidar, torch.as_tensor(positive), torch.as_tensor(negative)


@pytest.mark.parametrize("margin", [0.5, 1.0, 3.0])
def test_batch_hard_matches_loop_reference(margin):
    radar, lidar, pos, neg = _places()
    got = float(batch_hard_joint_loss(radar, lidar, pos, neg, margin))
    want = _batch_hard_reference(radar, lidar, pos.numpy(), neg.numpy(), margin)
    assert got == pytest.approx(want, rel=1e-5)


def test_batch_hard_is_zero_when_places_are_apart_and_finite_on_duplicates():
    radar, lidar, pos, neg = _places()
    centres = torch.tensor([[0.0] * 6, [10.0] * 6, [-10.0] * 6])
    place = torch.arange(9) // 3
    sig = centres[place].clone().requires_grad_(True)  # radar == lidar: distance 0 pairs
    loss = batch_hard_joint_loss(sig, sig * 1.0, pos, neg, margin=1.0)
    assert float(loss.detach()) == 0.0
    loss_close = batch_hard_joint_loss(sig * 0.01, sig * 0.01, pos, neg, margin=1.0)
    loss_close.backward()
    assert float(loss_close.detach()) > 0
    assert torch.isfinite(sig.grad).all() and sig.grad.abs().sum() > 0


def test_batch_hard_without_any_negative_is_a_zero_with_a_graph():
    radar, lidar, pos, _ = _places()
    radar.requires_grad_(True)
    loss = batch_hard_joint_loss(radar, lidar, pos, torch.zeros_like(pos), 1.0)
    loss.backward()
    assert float(loss.detach()) == 0.0 and (radar.grad == 0).all()


def test_batch_hard_with_a_memory_matches_loop_reference():
    """Memory frames are negatives where their mask says so, in the negative's modality."""
    radar, lidar, pos, neg = _places()
    g = torch.Generator().manual_seed(5)
    stored = torch.randn(2, 11, 6, generator=g) * 0.5  # near the batch: they win often
    stored_neg = torch.rand(9, 11, generator=g) > 0.4
    got = float(batch_hard_joint_loss(radar, lidar, pos, neg, 1.0, memory=(stored, stored_neg)))
    want = _batch_hard_reference(radar, lidar, pos.numpy(), neg.numpy(), 1.0, (stored, stored_neg))
    without = float(batch_hard_joint_loss(radar, lidar, pos, neg, 1.0))
    assert got == pytest.approx(want, rel=1e-5)
    assert got > without  # the memory's nearer negatives made the loss harder
    nothing = (stored, torch.zeros_like(stored_neg))  # no memory frame counts as a negative
    assert float(batch_hard_joint_loss(radar, lidar, pos, neg, 1.0, memory=nothing)) == without
