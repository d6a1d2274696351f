"""FAISS, KD-tree and numpy retrieval agree; the approximate indexes stay close to exact."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from radar2lidar.config import EvaluationConfig
from radar2lidar.evaluation.knn import knn, knn_from_config, pairwise_distances


@pytest.fixture
def data():
    rng = np.random.default_rng(0)
    return rng.normal(size=(500, 16)).astype(np.float32), rng.normal(size=(60, 16)).astype(
        np.float32
    )


def test_exact_backends_agree(data):
    db, q = data
    results = {b: knn(db, q, 10, backend=b) for b in ("faiss", "kdtree", "numpy")}
    truth = cdist(q, db)
    order = np.argsort(truth, axis=1)[:, :10]
    for backend, (dist, idx) in results.items():
        np.testing.assert_array_equal(idx, order, err_msg=backend)
        np.testing.assert_allclose(dist, np.take_along_axis(truth, order, 1), rtol=1e-4)


def _overlap(exact: np.ndarray, idx: np.ndarray) -> float:
    """Mean share of each query's exact k nearest that `idx` found."""
    return float(np.mean([len(set(a) & set(b)) / len(a) for a, b in zip(exact, idx, strict=True)]))


@pytest.mark.parametrize(
    ("kind", "starved"), [("ivf", {"nprobe": 1}), ("hnsw", {"hnsw_m": 4, "ef_search": 1})]
)
def test_approximate_indexes_close_to_exact(data, kind, starved):
    db, q = data
    _, exact = knn(db, q, 10, backend="numpy")
    dist, idx = knn(db, q, 10, backend="faiss", index=kind, nprobe=8)
    recall = _overlap(exact, idx)
    assert recall >= 0.8, recall
    assert np.all(np.diff(dist, axis=1) >= -1e-6)
    # the control: the same index starved of probes must miss neighbours (at random 16-D
    # points, about 0.2 of them found); a knn that silently ran flat search would find all
    _, poor = knn(db, q, 10, backend="faiss", index=kind, **starved)
    assert _overlap(exact, poor) < 0.5


def test_k_is_clipped_and_shapes_checked(data):
    db, q = data
    dist, idx = knn(db[:3], q, 10, backend="kdtree")
    assert idx.shape == (60, 3)
    with pytest.raises(ValueError, match="dims"):
        knn(db, q[:, :5], 1)
    with pytest.raises(ValueError, match="2-D"):
        knn(db[0], q, 1)


def test_from_config_and_pairwise(data):
    db, q = data
    _, a = knn_from_config(db, q, 5, EvaluationConfig(backend="faiss"))
    _, b = knn_from_config(db, q, 5, EvaluationConfig(backend="numpy"))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(pairwise_distances(db, q), cdist(q, db), rtol=1e-4, atol=1e-5)
