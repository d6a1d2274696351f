"""An ensemble's shortlist: each member's own signature shortlist, interleaved (issue 22).

The joined signature's distance sums the members' squared distances, so a member that misplaces
a query pulls wrong places into the list the others would have kept them out of: in the
simulator's render of the seq07 re-drive the shipped pair's joined shortlist of 50 missed 6.5 %
of the true places among 10,000 wrong ones, its members' interleaved lists 2.5 %
(docs/benchmarks.md, "An ensemble's shortlist"). The re-rank then takes the first K of the
interleaved list, as it takes the first K of one network's.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from radar2lidar.config import EvaluationConfig
from radar2lidar.evaluation.density import signature_shortlist
from radar2lidar.evaluation.retrieval import Retrieval


def member_columns(signatures: np.ndarray, members: int) -> list[np.ndarray]:
    """Each member's own signatures [N, D] out of an ensemble's joined [N, M * D] ones
    (`model.ensemble.joined_signatures`; its common scale changes no ranking), each contiguous
    so that an index built on it is found again; one network's are returned as they are."""
    if members == 1:
        return [signatures]
    return [np.ascontiguousarray(part) for part in np.split(signatures, members, axis=1)]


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
    databases: Sequence[np.ndarray],
    queries: Sequence[np.ndarray],
    k: int,
    cfg: EvaluationConfig,
    scales: Sequence[np.ndarray] | None = None,
) -> Retrieval:
    """`signature_shortlist` of each member's signatures (`member_columns`), with its own
    places' `scales` when given, `interleaved`: one network's is its own shortlist."""
    scales = [None] * len(databases) if scales is None else scales
    parts = [
        signature_shortlist(db, q, k, cfg, s)
        for db, q, s in zip(databases, queries, scales, strict=True)
    ]
    return parts[0] if len(parts) == 1 else interleaved(parts)
