"""Metric-learning losses: the joint triplet loss (paper Eq. 1-2) and its batch-hard form, the
transformation loss of the separate-network variant (Fig. 4C) and DiSCO's quadruplet loss for the
single-sensor baseline.

Every loss pairs row i of one tensor with row i of the others only: no slicing or reshaping that
could mix samples across rows (the published joint loss slices [0:B-1] and reshapes).
"""

from __future__ import annotations

import torch


def pair_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Row-wise plain Euclidean distance, [..., D] x [..., D] -> [...]."""
    return torch.linalg.vector_norm(a - b, dim=-1)


def joint_triplet_loss(
    anchor: dict[str, torch.Tensor],
    positive: dict[str, torch.Tensor],
    negative: dict[str, torch.Tensor],
    margin: float = 1.0,
) -> torch.Tensor:
    """Mean over the batch and all 8 modality triples of max(0, m + d(a, p) - d(a, n)).

    Each argument maps 'radar' and 'lidar' to [B, D] signatures of the same B frames.
    """
    mods = ("radar", "lidar")
    a = torch.stack([anchor[m] for m in mods])  # [2, B, D]
    p = torch.stack([positive[m] for m in mods])
    n = torch.stack([negative[m] for m in mods])
    d_ap = pair_distance(a[:, None], p[None, :])  # [anchor mod, positive mod, B]
    d_an = pair_distance(a[:, None], n[None, :])  # [anchor mod, negative mod, B]
    hinge = margin + d_ap[:, :, None] - d_an[:, None, :]  # [a mod, p mod, n mod, B]
    return torch.relu(hinge).mean()


def _pairwise_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """[..., N, D] x [..., M, D] -> [..., N, M] Euclidean distances by one matmul.

    The clamp keeps the gradient finite where a row meets itself (distance 0).
    """
    sq = a.pow(2).sum(-1)[..., :, None] + b.pow(2).sum(-1)[..., None, :] - 2 * a @ b.mT
    return sq.clamp_min(1e-12).sqrt()


def batch_hard_joint_loss(
    radar: torch.Tensor,
    lidar: torch.Tensor,
    positive: torch.Tensor,
    negative: torch.Tensor,
    margin: float = 1.0,
    anchors: slice | None = None,
    memory: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> torch.Tensor:
    """The joint triplet loss with batch-hard mining over every frame of the batch.

    radar, lidar: [N, D] signatures of the same N frames. positive, negative: [N, N] boolean
    masks of frame pairs that count as the same place or as another place (pairs in between
    count as neither). For every anchor signature (either modality) and each of the 8 modality
    triples, the farthest positive and the nearest negative among all N frames of the batch make
    one hinge max(0, m + d(a, p) - d(a, n)), as in the paper's loss but with the batch's hardest
    pair instead of a random one. A frame's other modality is its own positive: the cross-modal
    gap at one place is mined too. Anchors lacking a positive or a negative in a modality drop
    out of that term; the loss is the mean over the rest.

    `anchors` keeps only that slice of the frames as anchors, still mined against all N, and
    divides their hinges' sum by the count over all N: the losses of disjoint slices add up to
    the whole batch's loss, which is how a rank of a distributed run takes its share.

    `memory` (signatures [2, M, D] of earlier frames, [N, M] mask of those that are negatives of
    each frame) widens the search for the nearest negative to those M frames as well, in the
    negative's modality; positives stay in the batch.
    """
    rows = slice(None) if anchors is None else anchors
    sig = torch.stack([radar, lidar])  # [2, N, D]
    n = len(radar)
    itself = torch.eye(n, dtype=torch.bool, device=sig.device)
    same_mod = torch.eye(2, dtype=torch.bool, device=sig.device)[:, :, None, None]
    pos = positive[None, None] & ~(same_mod & itself)  # a signature is not its own positive
    neg = negative[None, None].expand_as(pos)
    has_neg = neg.any(-1)
    d = _pairwise_distance(sig[:, None, rows], sig[None, :])  # [anchor mod, candidate mod, A, N]
    hardest_pos = torch.where(pos[..., rows, :], d, torch.zeros_like(d)).amax(-1)
    hardest_neg = torch.where(neg[..., rows, :], d, torch.full_like(d, torch.inf)).amin(-1)
    if memory is not None:
        stored, stored_neg = memory
        d_stored = _pairwise_distance(sig[:, None, rows], stored[None].to(sig.dtype))
        inf = torch.full_like(d_stored, torch.inf)
        hardest_neg = torch.minimum(
            hardest_neg, torch.where(stored_neg[rows], d_stored, inf).amin(-1)
        )
        has_neg = has_neg | stored_neg.any(-1)
    valid = pos.any(-1)[:, :, None] & has_neg[:, None, :]  # [a mod, p mod, n mod, N]
    hinge = margin + hardest_pos[:, :, None] - hardest_neg[:, None, :]  # [a, p, n mod, A]
    if not valid.any():
        return d.sum() * 0.0  # no pair to learn from: a zero that keeps the graph
    if anchors is None:
        return torch.relu(hinge[valid]).mean()
    return torch.relu(hinge[valid[..., rows]]).sum() / valid.sum()


def transformation_loss(radar: torch.Tensor, lidar: torch.Tensor) -> torch.Tensor:
    """L2 = mean over frames of ||F_R - F_L||: pulls the two networks' signatures together."""
    return pair_distance(radar, lidar).mean()


def quadruplet_loss(
    anchor: torch.Tensor,
    positive: torch.Tensor,
    negative: torch.Tensor,
    other: torch.Tensor,
    margins: tuple[float, float] = (0.5, 0.2),
) -> torch.Tensor:
    """DiSCO's quadruplet loss (after PointNetVLAD), one positive and one negative per anchor.

    mean max(0, m1 + d(a, p) - d(a, n)) + mean max(0, m2 + d(a, p) - d(o, n)), with d the
    squared Euclidean distance as in DiSCO and `other` a frame far from anchor, positive and
    negative. DiSCO's supervised yaw term is left out: our signature is yaw-invariant by design
    and the paper's comparison concerns place retrieval.
    """
    m1, m2 = margins
    d_ap = (anchor - positive).pow(2).sum(-1)
    d_an = (anchor - negative).pow(2).sum(-1)
    d_on = (other - negative).pow(2).sum(-1)
    return torch.relu(m1 + d_ap - d_an).mean() + torch.relu(m2 + d_ap - d_on).mean()
