"""Retrieval at map scale: the index chosen by size, its cache beside the bank, its recall
against exact search, and the bank searched in place (memory-mapped, never copied)."""

from __future__ import annotations

import dataclasses
import json
import tracemalloc

import numpy as np
import pytest
from scipy.spatial.distance import cdist
from typer.testing import CliRunner

from radar2lidar.config import EvaluationConfig
from radar2lidar.errors import DatasetError
from radar2lidar.evaluation.ann import (
    FLAT_MAX_PLACES,
    PROBE_DIVISOR,
    IndexPlan,
    ann_search,
    build_index,
    exact_rerank,
    plan_index,
    row_norms,
)
from radar2lidar.inference.embedder import save_signatures
from radar2lidar.inference.signature_index import open_bank_index, signature_vectors
from radar2lidar.simulation.signature_bank import SyntheticBank, write_synthetic_bank

SMALL_IVF = {"kind": "ivfpq", "nlist": 16, "nprobe": 4, "train_size": 2000}


def _save_bank(path, lidar: np.ndarray, compressed: bool = False) -> None:
    n, d = lidar.shape
    sigs = {
        "radar": lidar,
        "lidar": lidar,
        "poses": np.zeros((n, 3)),
        "timestamps": np.arange(n, dtype=np.int64),
    }
    if compressed:
        np.savez_compressed(path, method="joint", signature_size=np.int64(8), **sigs)
    else:
        save_signatures(path, sigs, "joint", "test", int(np.sqrt(d)))


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    """A small synthetic bank (.npy) with its queries: 4,000 places of 64 values."""
    spec = SyntheticBank(4000, signature_size=8, drive_places=400, query_noise=1.0)
    path = tmp_path_factory.mktemp("bank") / "bank.npy"
    queries, places = write_synthetic_bank(path, spec, 200)
    return spec, path, queries, places


def test_the_index_kind_and_its_settings_follow_the_size():
    assert plan_index(FLAT_MAX_PLACES, 1024).kind == "flat"
    big, bigger = plan_index(FLAT_MAX_PLACES + 1, 1024), plan_index(1_000_000, 1024)
    assert big.kind == bigger.kind == "ivfpq"
    assert big.nlist < bigger.nlist and big.nprobe <= bigger.nprobe
    assert (1024 // 2) < bigger.nlist <= 2048 and bigger.pca == 128 and bigger.pq_m == 64
    assert bigger.nprobe == bigger.nlist // PROBE_DIVISOR
    over = plan_index(1_000_000, 1024, kind="hnsw", nprobe=3, pca=None)
    assert over.kind == "hnsw" and over.nprobe == 3 and over.pca == 128
    assert plan_index(10, 1024, kind="ivfpq", nlist=4).factory(1024).startswith("PCAR128,IVF4,")
    with pytest.raises(ValueError, match="unknown index settings"):
        plan_index(10, 64, nprob=3)
    with pytest.raises(ValueError, match="does not divide"):
        plan_index(10, 64, kind="ivfpq", pq_m=7)


def test_the_index_is_saved_beside_the_bank_read_back_and_rebuilt_when_it_changes(tmp_path):
    rng = np.random.default_rng(0)
    bank = tmp_path / "sigs.npz"
    _save_bank(bank, rng.random((3000, 64), dtype=np.float32))
    q = rng.random((20, 64), dtype=np.float32)
    first = open_bank_index(bank, **SMALL_IVF)
    assert first.built and first.path.parent == tmp_path and first.path.is_file()
    again = open_bank_index(bank, **SMALL_IVF)
    assert not again.built and again.path == first.path
    np.testing.assert_array_equal(first.search(q, 5)[1], again.search(q, 5)[1])

    probes = open_bank_index(bank, **{**SMALL_IVF, "nprobe": 1})  # read only by the search
    assert not probes.built and probes.path == first.path and probes.plan.nprobe == 1
    assert not np.array_equal(probes.search(q, 5)[1], first.search(q, 5)[1])

    other_plan = open_bank_index(bank, **{**SMALL_IVF, "nlist": 8})  # settings are in the digest
    assert other_plan.built and other_plan.path != first.path and not first.path.exists()

    _save_bank(bank, rng.random((3000, 64), dtype=np.float32))  # same size, new content
    changed = open_bank_index(bank, **SMALL_IVF)
    assert changed.built and changed.path != first.path
    assert list(tmp_path.glob("sigs.lidar.*.faiss")) == [changed.path]

    changed.path.write_bytes(b"not an index")  # a damaged cache is rebuilt, not trusted
    assert open_bank_index(bank, **SMALL_IVF).built


def test_the_approximate_index_keeps_the_recall_of_exact_search(synthetic):
    spec, path, queries, places = synthetic
    vectors = signature_vectors(path)
    _, exact = ann_search(vectors, None, IndexPlan("flat"), queries, 1)

    def recall(top1):
        (qd, qs), (md, ms) = spec.drive_and_step(places), spec.drive_and_step(top1)
        return np.mean((qd == md) & (np.abs(qs - ms) * spec.spacing_m <= 3))

    assert recall(exact[:, 0]) > 0.8  # the bank is neither trivial nor hopeless
    for kind in ("ivfpq", "hnsw"):
        found = open_bank_index(path, kind=kind, nlist=32, nprobe=8, shortlist=64)
        top1 = found.search(queries, 1)[1][:, 0]
        assert recall(top1) >= recall(exact[:, 0]) - 0.02, kind
        assert np.mean(top1 == exact[:, 0]) > 0.9, kind
    crude = open_bank_index(path, kind="ivfpq", nlist=32, nprobe=1, shortlist=1)
    assert np.mean(crude.search(queries, 1)[1][:, 0] == exact[:, 0]) < 0.9  # the check can fail


def test_the_search_probes_as_many_cells_as_its_plan_says(synthetic):
    """One index, searched under plans that differ only in probes: each plan's own probes are
    used, whichever plan built the index (a benchmark sweeping probes relies on it)."""
    _, path, queries, _ = synthetic
    vectors = signature_vectors(path)
    _, exact = ann_search(vectors, None, IndexPlan("flat"), queries, 1)
    every = plan_index(*vectors.shape, **(SMALL_IVF | {"nprobe": SMALL_IVF["nlist"]}))
    one = dataclasses.replace(every, nprobe=1)
    index = build_index(vectors, every)

    def as_exact(plan):
        return np.mean(ann_search(vectors, index, plan, queries, 1)[1][:, 0] == exact[:, 0])

    first, full, again = as_exact(one), as_exact(every), as_exact(one)
    assert first < full - 0.1 and again == first  # each search used its own plan's probes


def test_the_bank_is_memory_mapped_and_never_copied(tmp_path):
    rng = np.random.default_rng(1)
    lidar = rng.random((20_000, 256), dtype=np.float32)
    bank = tmp_path / "sigs.npz"
    _save_bank(bank, lidar)
    vectors = signature_vectors(bank)
    assert isinstance(vectors, np.memmap) and not vectors.flags.writeable
    np.testing.assert_array_equal(vectors[::997], lidar[::997])
    tracemalloc.start()
    try:
        for kind in ("flat", "ivfpq"):
            index = open_bank_index(bank, kind=kind, nlist=16, train_size=1000, shortlist=16)
            assert isinstance(index.vectors, np.memmap)
            index.search(lidar[:200], 5)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < lidar.nbytes / 4, f"{peak / 2**20:.1f} MB allocated for a 20 MB bank"


def test_banks_that_cannot_be_mapped_are_named(tmp_path):
    compressed = tmp_path / "compressed.npz"
    _save_bank(compressed, np.ones((10, 64), np.float32), compressed=True)
    with pytest.raises(DatasetError, match="compressed"):
        signature_vectors(compressed)
    broken = tmp_path / "broken.npz"
    broken.write_bytes(b"PK not really")
    with pytest.raises(DatasetError, match="broken.npz"):
        signature_vectors(broken)
    wrong = tmp_path / "wrong.npy"
    np.save(wrong, np.ones((10, 64), np.float64))
    with pytest.raises(DatasetError, match="float64"):
        signature_vectors(wrong)


def test_benchmark_retrieval_command(tmp_path):
    from radar2lidar.cli.main import app

    out = tmp_path / "bench"
    args = ["benchmark", "retrieval", "--places", "1200", "--queries", "30"]
    args += ["--single-queries", "5", "--kind", "ivfpq", "--nlist", "16", "--out", str(out)]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    res = json.loads((out / "retrieval_benchmark.json").read_text())
    assert res["places"] == 1200 and res["dim"] == 1024 and res["index_built"]
    assert res["factory"].startswith("PCAR128,IVF16,")
    assert res["ms_per_query_single"] > 0
    # exact search by another route: one drive of places 1 m apart, so a top-1 is right within
    # 3 places of the query's own; these noisy copies are clearly separable
    bank = np.load(next(out.glob("bank_*.npy")))
    with np.load(next(out.glob("bank_*.queries.npz"))) as z:
        queries, places = z["signatures"], z["places"]
    top1 = np.argmin(cdist(queries, bank, "sqeuclidean"), axis=1)
    exact = float(np.mean(np.abs(top1 - places) <= 3))
    assert exact >= 0.9 and res["recall_at_1_exact"] == pytest.approx(exact)
    # the index is approximate, but a broken one could not come this close
    assert res["recall_at_1_index"] >= exact - 0.1 and res["top1_agreement_with_exact"] >= 0.9
    assert res["recall_at_1_loss_points"] == pytest.approx(
        100 * (res["recall_at_1_exact"] - res["recall_at_1_index"])
    )
    r = CliRunner().invoke(app, args)  # the rerun reads the bank and the index back
    assert r.exit_code == 0 and "read from disk" in r.output, r.output
    bad = CliRunner().invoke(app, [*args[:6], "--kind", "lsh"])
    assert bad.exit_code == 2


def test_knn_chooses_its_index_by_database_size(synthetic, monkeypatch):
    """`knn`'s default ("auto", what evaluate and localize use) is exact flat search up to
    FLAT_MAX_PLACES places, and the re-ranked IVF-PQ of `ann` above it."""
    import radar2lidar.evaluation.ann as ann
    from radar2lidar.evaluation.knn import knn

    _, _, queries, _ = synthetic
    vectors = np.asarray(signature_vectors(synthetic[1]))
    exact_d, exact_i = knn(vectors, queries, 5, index="flat")
    auto_d, auto_i = knn(vectors, queries, 5)
    assert np.array_equal(auto_i, exact_i) and np.array_equal(auto_d, exact_d)
    built, build_index = [], ann.build_index
    monkeypatch.setattr(ann, "FLAT_MAX_PLACES", len(vectors) - 1)
    monkeypatch.setattr(ann, "build_index", lambda v, plan: built.append(plan.kind) or
                        build_index(v, plan))  # fmt: skip
    _, big_i = knn(vectors, queries, 5)
    assert built == ["ivfpq"]
    plan = plan_index(len(vectors), vectors.shape[1])
    want_d, want = ann_search(vectors, build_index(vectors, plan), plan, queries, 5)
    assert np.array_equal(big_i, want)  # the plan's re-ranked shortlist, as ann gives it
    big_d, _ = knn(vectors, queries, 5)  # with the cached row norms: not a bit changed
    assert np.array_equal(big_d, want_d)
    # with the plan's probes: FAISS's default of one IVF cell lost most nearest places
    assert np.mean(big_i[:, 0] == exact_i[:, 0]) >= 0.9


def test_knn_builds_the_automatic_index_once_per_database(synthetic, monkeypatch):
    """A second search of the same array reuses its index; a slice, a copy, or rows rewritten
    in place get their own, so no search reads a stale index."""
    import radar2lidar.evaluation.ann as ann
    from radar2lidar.evaluation.knn import knn, warm_index

    _, _, queries, _ = synthetic
    vectors = np.asarray(signature_vectors(synthetic[1]), np.float32)
    built, build_index = [], ann.build_index
    monkeypatch.setattr(ann, "FLAT_MAX_PLACES", 100)
    monkeypatch.setattr(ann, "build_index", lambda v, plan: built.append(len(v)) or
                        build_index(v, plan))  # fmt: skip
    warm_index(vectors, EvaluationConfig())
    first = knn(vectors, queries, 5)
    assert np.array_equal(knn(vectors, queries, 5)[1], first[1]) and built == [len(vectors)]
    head = vectors[:-10]
    knn(head, queries, 5)
    copy = vectors.copy()
    assert np.array_equal(knn(copy, queries, 5)[1], first[1])
    assert built == [len(vectors), len(head), len(vectors)]
    copy[:] = copy[::-1]  # the same memory, other places
    _, moved = knn(copy, queries, 5)
    assert len(built) == 4 and np.mean(moved[:, 0] == len(vectors) - 1 - first[1][:, 0]) > 0.9


def test_the_evaluation_config_sets_the_automatic_index_probes(synthetic, monkeypatch):
    """`evaluation.index_probes` reaches the automatic index's search (its default: the plan's,
    every cell), and one index, warmed before, serves both settings: probes are read only by
    the search."""
    import radar2lidar.evaluation.ann as ann
    from radar2lidar.evaluation.knn import knn, knn_from_config, warm_index

    _, _, queries, _ = synthetic
    vectors = np.asarray(signature_vectors(synthetic[1]), np.float32)
    _, exact = knn(vectors, queries, 1, index="flat")
    built, build_index = [], ann.build_index
    monkeypatch.setattr(ann, "FLAT_MAX_PLACES", 100)
    monkeypatch.setattr(ann, "build_index", lambda v, plan: built.append(plan.nprobe) or
                        build_index(v, plan))  # fmt: skip
    agree = {}
    for probes in (None, 1):
        cfg = EvaluationConfig(index_probes=probes)
        warm_index(vectors, cfg)
        agree[probes] = np.mean(knn_from_config(vectors, queries, 1, cfg)[1][:, 0] == exact[:, 0])
    every = plan_index(len(vectors), vectors.shape[1]).nlist // PROBE_DIVISOR
    assert built == [every] and agree[1] < agree[None] - 0.1


def test_the_exact_re_rank_of_a_long_shortlist_works_in_blocks_that_fit_its_budget():
    """Ranking every place (the scale study's full ranking) gathers S rows a query: in blocks
    of queries under the budget, with the answers of one block for all."""
    rng = np.random.default_rng(0)
    vectors = rng.normal(size=(500, 16)).astype(np.float32)
    queries = rng.normal(size=(20, 16)).astype(np.float32)
    cand = np.stack([rng.permutation(500)[:300] for _ in range(20)])
    cand[:, -5:] = -1  # padding, as an index returns it
    whole = exact_rerank(vectors, queries, cand, 50, block_bytes=2**40)
    tracemalloc.start()
    blocks = exact_rerank(vectors, queries, cand, 50, block_bytes=300 * 16 * 4)  # 1 query
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    np.testing.assert_array_equal(blocks[1], whole[1])
    np.testing.assert_allclose(blocks[0], whole[0], rtol=1e-5)
    assert peak < 5 * 300 * 16 * 4  # a few copies of one query's rows, not twenty
    truth = cdist(queries, vectors).astype(np.float32)
    best = np.take_along_axis(truth, np.where(cand >= 0, cand, 0), axis=1)
    best = np.sort(np.where(cand >= 0, best, np.inf), axis=1)[:, :50]
    np.testing.assert_allclose(whole[0], best, rtol=1e-4)


@pytest.mark.parametrize("dim", [7, 128, 1024])
def test_the_rows_norms_change_no_bit_of_the_exact_re_rank(dim):
    """The cached `row_norms` only spare `exact_rerank` a pass over the gathered rows: the same
    distances and order to the bit, also for rows that do not start on an aligned address (a
    bank memory-mapped from inside an .npz) and for padded candidates."""
    rng = np.random.default_rng(dim)
    buffer = np.zeros(600 * dim * 4 + 4, np.uint8)
    vectors = np.ndarray((600, dim), np.float32, buffer=buffer, offset=4)
    vectors[:] = rng.gamma(2.0, 1.0, (600, dim))
    queries = rng.gamma(2.0, 1.0, (9, dim)).astype(np.float32)
    cand = np.stack([rng.permutation(600)[:400] for _ in range(9)])
    cand[:, -3:] = -1
    plain = exact_rerank(vectors, queries, cand, 400)
    cached = exact_rerank(vectors, queries, cand, 400, norms=row_norms(vectors))
    assert np.array_equal(plain[0], cached[0]) and np.array_equal(plain[1], cached[1])
    changed = row_norms(vectors) * np.float32(1 + 1e-6)  # a table that differs is used
    assert not np.array_equal(exact_rerank(vectors, queries, cand, 400, norms=changed)[0],
                              plain[0])  # fmt: skip
