"""Metrics at real scale: two real Oxford drives of one route, with position-like descriptors.

With the full-matrix limit lowered below its 2k x 9k pairs, this exercises the streamed PR and
the approximate index on real trajectories (revisits, stops, lane changes) rather than toy loops.
"""

from __future__ import annotations

import numpy as np

from radar2lidar.config import EvaluationConfig
from radar2lidar.evaluation.metrics import recall_at_n
from radar2lidar.pipelines.evaluate import retrieve_descriptors, task_metrics


def test_two_real_drives_with_noisy_position_descriptors(real_maps):
    db = np.loadtxt(real_maps / "oxford" / "poses_seq01.txt")
    q = np.loadtxt(real_maps / "oxford" / "poses_seq02.txt")[::4]  # every 4th: test speed
    rng = np.random.default_rng(0)
    db_desc = db[:, :2].astype(np.float32)
    q_desc = (q[:, :2] + rng.normal(0, 1.0, (len(q), 2))).astype(np.float32)
    cfg = EvaluationConfig(index="ivf", full_matrix_max_pairs=1_000_000)
    assert len(q) * len(db) > cfg.full_matrix_max_pairs
    r = retrieve_descriptors(q_desc, db_desc, cfg)
    m = task_metrics(r, q, db, cfg)
    assert m["pr_mode"] == "top-1000"
    assert m["pr_coverage"] > 0.99  # stops put many frames at one place; k must cover them
    assert m["queries_with_match"] > 0.9 * len(q)  # same route, same map frame
    assert m["recall@1_matched"] >= m["recall@1"] > 0.8
    assert m["recall@n"][-1] > 0.95
    assert 0.9 < m["max_f1"] <= 1
    exact = recall_at_n(
        retrieve_descriptors(q_desc, db_desc, EvaluationConfig(), with_pr=False).ranking,
        q,
        db,
        3.0,
        1,
    )
    assert abs(exact["recall@1"] - m["recall@1"]) < 0.02  # IVF close to the flat index
