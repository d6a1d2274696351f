"""Joint + exhaustive re-rank: the coarse stage over every frame, then the full shift search."""

from __future__ import annotations

import numpy as np
import pytest

from radar2lidar.evaluation.exhaustive_rerank import coarse_index, exhaustive_rerank, ring_spectra
from radar2lidar.evaluation.rerank import shift_search, shift_to_yaw

RINGS, SECTORS = 8, 120


def band_limited(rng: np.random.Generator, n: int, frequencies: int) -> np.ndarray:
    """Random images [n, R, S] with nothing above `frequencies` rfft bins along the sectors."""
    spectra = rng.normal(size=(n, RINGS, frequencies)) + 1j * rng.normal(
        size=(n, RINGS, frequencies)
    )
    full = np.zeros((n, RINGS, SECTORS // 2 + 1), complex)
    full[:, :, 1:frequencies] = spectra[:, :, 1:]  # zero mean: the stage compares unit images
    images = np.fft.irfft(full, n=SECTORS, axis=2)
    return (images / images.std(axis=(1, 2), keepdims=True)).astype(np.float32)  # unit power


@pytest.mark.parametrize("components", [RINGS, 3])
def test_coarse_stage_is_the_exact_correlation_for_band_limited_images(components: int):
    """Below its frequency cut, and with the rings' spectra in the span it keeps, the coarse
    stage loses nothing: a frame turned by a multiple of its shift step scores as high as the
    frame against itself, above every other frame."""
    rng = np.random.default_rng(0)
    freqs = 15  # 2 x 15 shifts: one every 4 sectors
    db = band_limited(rng, 300, freqs)
    if components < RINGS:  # every ring a mix of 3 profiles: 3 components span the database
        db = np.einsum("nps,rp->nrs", db[:, :components], rng.normal(size=(RINGS, components)))
    queries = np.roll(db[[7, 150, 299]], 8, axis=2)
    index = coarse_index(db, freqs, components)
    assert index.spectra.shape == (freqs, components, 300) and len(index) == 300
    assert index.spectra.dtype == np.complex64
    scores = index.scores(queries)
    self_score = index.scores(db[:1])[0, 0]
    np.testing.assert_array_equal(scores.argmax(axis=1), [7, 150, 299])
    np.testing.assert_allclose(scores.max(axis=1), self_score, rtol=1e-4)
    assert np.sort(scores, axis=1)[:, -2].max() < 0.8 * self_score
    np.testing.assert_allclose(index.head(10).scores(queries), scores[:, :10], rtol=1e-5)


def test_components_lose_nothing_within_the_span_and_something_below_it():
    """Every score, not only the best: kept components that span the rings' spectra give the
    scores of all 40 rings; one component fewer does not (the control)."""
    rng = np.random.default_rng(4)
    base = band_limited(rng, 200, 15)
    db = np.einsum("nps,rp->nrs", base[:, :3], rng.normal(size=(RINGS, 3)))
    queries = np.roll(db[:5], 3, axis=2) + 0.5 * rng.normal(size=(5, RINGS, SECTORS))
    full = coarse_index(db, 15, RINGS).scores(queries)
    np.testing.assert_allclose(coarse_index(db, 15, 3).scores(queries), full, atol=1e-5)
    assert np.abs(coarse_index(db, 15, 2).scores(queries) - full).max() > 1e-2


def test_exhaustive_rerank_finds_the_frame_anywhere_in_the_database():
    """The true frame far down any first-stage order is still found, with its yaw, and the head
    of the ranking is the full shift search's order and distances."""
    rng = np.random.default_rng(1)
    db = band_limited(rng, 2000, 12) + 0.05 * rng.normal(size=(2000, RINGS, SECTORS)).astype(
        np.float32
    )
    truth = np.array([1999, 1500, 3])
    queries = np.roll(db[truth], 5, axis=2) + 0.3 * rng.normal(size=(3, RINGS, SECTORS))
    r = exhaustive_rerank(queries, db, ranking_length=25, candidates=50)
    np.testing.assert_array_equal(r.ranking[:, 0], truth)
    assert r.ranking.shape == (3, 50)  # the re-ranked head is kept even beyond the length
    exact, shift = shift_search(queries, db, r.ranking[:, :50])
    np.testing.assert_allclose(r.distances[:, :50], exact, rtol=1e-5)
    assert np.all(np.diff(r.distances[:, :50], axis=1) >= 0)
    np.testing.assert_allclose(r.yaw, shift_to_yaw(shift[:, 0], SECTORS))
    np.testing.assert_allclose(r.yaw, 2 * np.pi * 5 / SECTORS)  # turned left by 5 sectors
    np.testing.assert_array_equal(r.top_index, r.ranking[:, :50])
    np.testing.assert_allclose(r.top_similarity, -r.distances[:, :50])


def test_full_ranking_holds_every_frame_once_with_the_tail_scored_worst():
    rng = np.random.default_rng(2)
    db = band_limited(rng, 120, 10)
    r = exhaustive_rerank(db[:4], db, ranking_length=120, candidates=10)
    assert r.ranking.shape == (4, 120)
    assert all(len(set(row)) == 120 for row in r.ranking)
    assert np.isinf(r.distances[:, 10:]).all() and np.isfinite(r.distances[:, :10]).all()
    np.testing.assert_array_equal(r.ranking[:, 0], np.arange(4))


@pytest.mark.parametrize("chunk", [7, 4096])
def test_database_spectra_do_not_depend_on_the_chunking(chunk: int):
    db = band_limited(np.random.default_rng(3), 50, 9)
    np.testing.assert_array_equal(ring_spectra(db, 9, chunk=chunk), ring_spectra(db, 9, 4096))
