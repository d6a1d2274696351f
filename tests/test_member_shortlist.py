"""An ensemble's shortlist: the joined signature's pool, re-ordered by each member and
interleaved (evaluation.member_shortlist)."""

from __future__ import annotations

import numpy as np

from radar2lidar.config import EvaluationConfig
from radar2lidar.evaluation.density import signature_shortlist
from radar2lidar.evaluation.member_shortlist import (
    interleaved,
    member_columns,
    member_distances,
    member_shortlist,
)
from radar2lidar.evaluation.retrieval import Retrieval


def interleaved_by_hand(rankings: list[np.ndarray]) -> np.ndarray:
    """The rankings' places rank by rank, each place once, as long as the shortest ranking."""
    length = min(r.shape[1] for r in rankings)
    rows = []
    for parts in zip(*rankings, strict=True):
        taken: list[int] = []
        for rank in range(length):
            for p in parts:
                if p[rank] not in taken:
                    taken.append(int(p[rank]))
        rows.append(taken[:length])
    return np.array(rows)


def test_interleaving_takes_each_members_first_place_then_each_ones_second():
    first = Retrieval(np.array([[4, 1, 2, 3]]), np.array([[0.1, 0.2, 0.3, 0.4]], np.float32))
    second = Retrieval(np.array([[1, 5, 4, 0]]), np.array([[1.1, 1.2, 1.3, 1.4]], np.float32))
    merged = interleaved([first, second])
    np.testing.assert_array_equal(merged.ranking, [[4, 1, 5, 2]])
    # place 1 is taken from the second ranking (its first), so it keeps that one's distance
    np.testing.assert_array_equal(merged.distances, np.float32([[0.1, 1.1, 1.2, 0.3]]))


def test_interleaving_matches_a_plain_loop_and_holds_every_members_first_k():
    rng = np.random.default_rng(0)
    rankings = [np.stack([rng.permutation(30)[:20] for _ in range(50)]) for _ in range(3)]
    parts = [Retrieval(r, rng.random(r.shape).astype(np.float32)) for r in rankings]
    merged = interleaved(parts).ranking
    np.testing.assert_array_equal(merged, interleaved_by_hand(rankings))
    for row, *heads in zip(merged, *(r[:, :4] for r in rankings), strict=True):
        assert set(np.concatenate(heads)) <= set(row[:12])
        assert len(set(row)) == len(row) == 20


def members_order_by_hand(db, q, members, pool, scales, exponent):
    """Each query's `pool` nearest joined signatures, ordered by each member's own distance over
    its scale**exponent, interleaved; then the rest of the joined order, to 60 places."""
    joined = np.argsort(np.linalg.norm(db[None] - q[:, None], axis=2), axis=1, kind="stable")
    head = joined[:, :pool]
    cols = np.split(np.arange(db.shape[1]), members)
    orders = []
    for m, c in enumerate(cols):
        d = np.linalg.norm(db[head][:, :, c] - q[:, None, c], axis=2) / scales[m][head] ** exponent
        orders.append(np.take_along_axis(head, np.argsort(d, axis=1, kind="stable"), 1))
    return np.concatenate([interleaved_by_hand(orders), joined[:, pool:]], axis=1)[:, :60]


def test_one_networks_shortlist_is_its_own_and_an_ensembles_its_members_order_of_one_pool():
    rng = np.random.default_rng(1)
    db = rng.normal(size=(200, 16)).astype(np.float32)
    q = (db[:7] + 0.5 * rng.normal(size=(7, 16))).astype(np.float32)
    cfg = EvaluationConfig(density_pool=40)
    scales = [rng.uniform(0.5, 2, 200).astype(np.float32) for _ in range(2)]
    for given in (None, scales[:1]):
        want = signature_shortlist(db, q, 60, cfg, None if given is None else given[0])
        got = member_shortlist(db, q, 1, 60, cfg, given)
        np.testing.assert_array_equal(got.ranking, want.ranking)
    got = member_shortlist(db, q, 2, 60, cfg, scales)
    assert got.ranking.shape == (7, 60) and np.isinf(got.distances[:, 40:]).all()
    np.testing.assert_array_equal(got.ranking, members_order_by_hand(db, q, 2, 40, scales, 0.5))
    unscaled = member_shortlist(db, q, 2, 60, cfg)
    ones = [np.ones(200, np.float32)] * 2
    np.testing.assert_array_equal(unscaled.ranking, members_order_by_hand(db, q, 2, 40, ones, 1))
    joined = signature_shortlist(db, q, 60, cfg)
    assert not np.array_equal(unscaled.ranking[:, :10], joined.ranking[:, :10])


def test_member_distances_are_each_members_own():
    rng = np.random.default_rng(3)
    db, q = rng.normal(size=(50, 12)), rng.normal(size=(40, 12))
    cand = rng.integers(0, 50, size=(40, 9))
    got = member_distances(db, q, cand, 3)
    for m, c in enumerate(np.split(np.arange(12), 3)):
        want = np.linalg.norm(db[cand][:, :, c] - q[:, None, c], axis=2)
        np.testing.assert_allclose(got[:, :, m], want, rtol=1e-5)
    assert [a.shape for a in member_columns(db, 3)] == [(50, 4)] * 3
