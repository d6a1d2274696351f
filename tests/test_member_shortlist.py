"""An ensemble's shortlist: each member's own signature shortlist, interleaved
(evaluation.member_shortlist), and the index cache that keeps each member's index."""

from __future__ import annotations

import numpy as np

from radar2lidar.config import EvaluationConfig
from radar2lidar.evaluation import ann, knn
from radar2lidar.evaluation.density import signature_shortlist
from radar2lidar.evaluation.member_shortlist import interleaved, member_columns, member_shortlist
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


def test_one_networks_shortlist_is_its_own_and_an_ensembles_is_its_members():
    rng = np.random.default_rng(1)
    db, q = rng.normal(size=(200, 16)).astype(np.float32), rng.normal(size=(7, 16))
    q = q.astype(np.float32)
    (alone,) = member_columns(db, 1)
    assert alone is db
    cfg = EvaluationConfig()
    want = signature_shortlist(db, q, 10, cfg)
    got = member_shortlist([db], [q], 10, cfg)
    np.testing.assert_array_equal(got.ranking, want.ranking)
    members_db, members_q = member_columns(db, 2), member_columns(q, 2)
    assert all(m.flags.c_contiguous and m.shape == (200, 8) for m in members_db)
    np.testing.assert_array_equal(np.concatenate(members_db, axis=1), db)
    scales = [rng.uniform(0.5, 2, 200).astype(np.float32) for _ in range(2)]
    got = member_shortlist(members_db, members_q, 10, cfg, scales)
    each = [
        signature_shortlist(d, x, 10, cfg, s)
        for d, x, s in zip(members_db, members_q, scales, strict=True)
    ]
    np.testing.assert_array_equal(got.ranking, interleaved_by_hand([e.ranking for e in each]))
    assert not np.array_equal(got.ranking, want.ranking)


def test_the_index_of_each_member_is_built_once_as_they_take_turns(monkeypatch):
    built = []
    build = ann.build_index
    monkeypatch.setattr(ann, "build_index", lambda db, plan: built.append(1) or build(db, plan))
    rng = np.random.default_rng(2)
    arrays = [rng.normal(size=(300, 8)).astype(np.float32) for _ in range(knn.KEPT_INDEXES)]
    plan = ann.plan_index(300, 8, kind="hnsw")
    for _ in range(3):
        for a in arrays:
            knn.auto_index(a, plan)
    assert len(built) == knn.KEPT_INDEXES
    knn.auto_index(rng.normal(size=(300, 8)).astype(np.float32), plan)  # one more: the oldest goes
    knn.auto_index(arrays[-1], plan)
    knn.auto_index(arrays[0], plan)
    assert len(built) == knn.KEPT_INDEXES + 2
