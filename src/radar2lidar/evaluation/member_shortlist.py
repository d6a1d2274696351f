"""An ensemble's shortlist: one pool of the joined signature, re-ordered by each member (issue 22).

The joined signature's distance sums the members' squared distances, so a member that misplaces
a query pulls wrong places into the list the others would have kept them out of: in the
simulator's render of the seq07 re-drive the shipped pair's joined shortlist of 50 missed 6.5 %
of the true places among 10,000 wrong ones. Each member's own order of the joined signature's
first `evaluation.density_pool` places, interleaved rank by rank, missed 2.5 %, as each
member's own index did (docs/benchmarks.md, "An ensemble's shortlist"). It costs the one index
search and each member's distance to the pool's places: 8.3 ms a query among 100,000. The
re-rank then takes the first K of it, as it takes the first K of one network's.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from radar2lidar.config import EvaluationConfig
from radar2lidar.evaluation.density import signature_shortlist
from radar2lidar.evaluation.knn import knn_from_config
from radar2lidar.evaluation.retrieval import Retrieval


def member_columns(signatures: np.ndarray, members: int) -> list[np.ndarray]:
    """Each member's own signatures [N, D] in an ensemble's joined [N, M * D] ones
    (`model.ensemble.joined_signatures`; their common scale changes no order), as views."""
    return np.split(np.asarray(signatures), members, axis=1)


def member_distances(
    database: np.ndarray, queries: np.ndarray, candidates: np.ndarray, members: int, chunk: int = 16
) -> np.ndarray:
    """float32 [Q, K, M]: each member's signature distance from each query [Q, M * D] to its
    candidates [Q, K] in `database` [N, M * D]; the candidates' rows are read once for all."""
    q = np.asarray(queries, np.float32).reshape(len(queries), 1, members, -1)
    out = np.empty((*candidates.shape, members), np.float32)
    for s in range(0, len(q), chunk):
        rows = np.asarray(database[candidates[s : s + chunk]], np.float32)
        diff = rows.reshape(*rows.shape[:2], members, -1) - q[s : s + chunk]
        out[s : s + chunk] = np.sqrt(np.einsum("ckmd,ckmd->ckm", diff, diff))
    return out


def interleaved(parts: Sequence[Retrieval]) -> Retrieval:
    """The rankings merged rank by rank (every part's first, then every part's second, ...),
    a place already taken dropped, as long as the shortest part: its first M * k places hold
    every part's first k. Each place keeps the distance of the part it was taken from."""
    length = min(p.ranking.shape[1] for p in parts)
    queries = len(parts[0].ranking)
    rows = np.stack([p.ranking[:, :length] for p in parts], axis=2).reshape(queries, -1)
    dist = np.stack([p.distances[:, :length] for p in parts], axis=2).reshape(queries, -1)
    # a place is a repeat where it follows itself in a stable sort: its first place comes first
    order = np.argsort(rows, axis=1, kind="stable")
    ordered = np.take_along_axis(rows, order, 1)
    repeat_ordered = np.zeros(rows.shape, bool)
    repeat_ordered[:, 1:] = ordered[:, 1:] == ordered[:, :-1]
    repeat = np.empty_like(repeat_ordered)
    np.put_along_axis(repeat, order, repeat_ordered, 1)
    kept = np.argsort(repeat, axis=1, kind="stable")[:, :length]  # first places, in their order
    return Retrieval(np.take_along_axis(rows, kept, 1), np.take_along_axis(dist, kept, 1))


def member_shortlist(
    database: np.ndarray,
    queries: np.ndarray,
    members: int,
    k: int,
    cfg: EvaluationConfig,
    scales: Sequence[np.ndarray] | None = None,
) -> Retrieval:
    """At least `k` places by the joined signatures: one network's `signature_shortlist`
    (rescaled by `scales[0]` when given). For M members, the first `cfg.density_pool` nearest
    by the configured index are ordered by each member's own distance (divided by its places'
    `scales` to the power `cfg.density_exponent` when given), the M orders `interleaved`; the
    rest of the ranking keeps its order behind them."""
    if members == 1:
        return signature_shortlist(database, queries, k, cfg, None if scales is None else scales[0])
    _, idx = knn_from_config(database, queries, min(max(k, cfg.density_pool), len(database)), cfg)
    head = idx[:, : cfg.density_pool]
    own = member_distances(database, queries, head, members)
    parts = []
    for m in range(members):
        d = own[:, :, m]
        if scales is not None:
            d = d / scales[m][head] ** cfg.density_exponent
        order = np.argsort(d, axis=1, kind="stable")
        parts.append(Retrieval(np.take_along_axis(head, order, 1), np.take_along_axis(d, order, 1)))
    pool = interleaved(parts)
    tail = np.full(idx[:, head.shape[1] :].shape, np.inf, np.float32)  # as `rescaled_shortlist`
    return Retrieval(
        np.concatenate([pool.ranking, idx[:, head.shape[1] :]], axis=1),
        np.concatenate([pool.distances.astype(np.float32), tail], axis=1),
    )
