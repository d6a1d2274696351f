"""The transfer measure on hand-made descriptors whose answers are known."""

from __future__ import annotations

import numpy as np

from radar2lidar.evaluation.transfer import correlation_distances, transfer_measure


def test_transfer_measure_reads_ranks_and_distances_as_built():
    """Three places along x, 20 m apart. Real scan 0 lies at place 0 but its signature sits by
    place 2's; its twin's sits by place 0's. Every figure follows from that by hand."""
    rng = np.random.default_rng(0)
    db_poses = np.array([[0.0, 0, 0], [20.0, 0, 0], [40.0, 0, 0]])
    query_poses = db_poses[:2].copy()
    db_sig = np.eye(3, dtype=np.float32) * 10
    real_sig = np.stack([db_sig[2] + [0, 1, 0], db_sig[1] + [1, 0, 0]])
    twin_sig = np.stack([db_sig[0] + [0, 1, 0], db_sig[1]])
    db_emb = rng.normal(size=(3, 4, 16)).astype(np.float32)
    real_emb = np.roll(db_emb[:2], 3, axis=2)  # each at its own place, turned
    twin_emb = real_emb + 0.01 * rng.normal(size=real_emb.shape).astype(np.float32)
    out = transfer_measure(
        {"signature": real_sig, "embedding": real_emb},
        {"signature": twin_sig, "embedding": twin_emb},
        {"signature": db_sig, "embedding": db_emb},
        query_poses,
        db_poses,
        distance=10.0,
    )
    assert out["signature_twin_true_rank"] == [1.0, 1.0]
    assert out["signature_real_rank_of_twin_top1"] == [3.0, 1.0]  # place 0 is scan 0's last
    np.testing.assert_allclose(out["signature_to_twin"], [np.sqrt(200), 1.0], rtol=1e-6)
    np.testing.assert_allclose(out["signature_to_true_place"], [np.sqrt(201), 1.0], rtol=1e-6)
    np.testing.assert_allclose(
        out["signature_to_nearest_wrong_place"], [1.0, np.sqrt(81 + 100)], rtol=1e-6
    )
    assert out["embedding_twin_true_rank"] == [1.0, 1.0]
    assert out["embedding_real_rank_of_twin_top1"] == [1.0, 1.0]
    np.testing.assert_allclose(out["embedding_to_true_place"], [0.0, 0.0], atol=1e-6)
    assert max(out["embedding_to_twin"]) < 1e-3 < min(out["embedding_to_nearest_wrong_place"])


def test_correlation_distances_do_not_depend_on_the_chunking():
    rng = np.random.default_rng(1)
    q, db = rng.normal(size=(3, 4, 16)), rng.normal(size=(10, 4, 16))
    full = correlation_distances(q, db)
    np.testing.assert_allclose(correlation_distances(q, db, chunk=3), full)
    assert full.shape == (3, 10) and np.all((full >= 0) & (full <= 2))
