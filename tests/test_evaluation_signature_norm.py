"""`evaluation.joint_signature_norm`: Joint's signatures compared with the re-rank's invariances."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from radar2lidar.config import EvaluationConfig
from radar2lidar.evaluation.signature_norm import (
    compared_signatures,
    dc_position,
    unit_signatures,
)
from radar2lidar.model.signature import fft_signature


@pytest.mark.parametrize(("size", "shape"), [(32, (40, 120)), (40, (40, 120)), (7, (9, 13))])
def test_dc_position_is_where_the_signature_keeps_a_constant_embedding(size, shape):
    sig = fft_signature(torch.full((1, *shape), 2.0), size).numpy()[0]
    assert np.flatnonzero(np.abs(sig) > 1e-5).tolist() == [dc_position(size)]


def test_unit_signatures_ignore_the_embeddings_mean_and_scale_as_the_rerank_does():
    """The raw signatures of E and 3 E + 5 differ; their unit signatures agree."""
    emb = torch.rand(4, 40, 120, generator=torch.Generator().manual_seed(0))
    raw, shifted = fft_signature(emb).numpy(), fft_signature(3 * emb + 5).numpy()
    assert not np.allclose(raw, shifted, atol=1e-2)
    np.testing.assert_allclose(unit_signatures(raw), unit_signatures(shifted), atol=1e-5)
    unit = unit_signatures(raw)
    np.testing.assert_allclose(np.linalg.norm(unit, axis=1), 1.0, atol=1e-6)
    assert (unit[:, dc_position(32)] == 0).all()


def test_unit_signatures_leave_their_input_and_zero_rows_alone():
    x = np.zeros((2, 16), np.float32)
    x[1, 3] = 2.0
    before = x.copy()
    out = unit_signatures(x)
    np.testing.assert_array_equal(x, before)
    assert (out[0] == 0).all() and out[1, 3] == pytest.approx(1.0)


@pytest.mark.parametrize("bad", [np.zeros(16), np.zeros((2, 15))])
def test_unit_signatures_refuse_what_is_not_a_square_crop(bad):
    with pytest.raises(ValueError, match="size \\* size"):
        unit_signatures(bad)


def test_raw_is_as_given_and_an_unknown_norm_names_the_choices():
    x = np.ones((2, 4), np.float32)
    assert compared_signatures(x, "raw") is x
    with pytest.raises(ValueError, match="raw"):
        compared_signatures(x, "cosine")
    with pytest.raises(ValueError):
        EvaluationConfig(joint_signature_norm="cosine")


@pytest.mark.parametrize("norm", ["raw", "unit"])
def test_joint_and_its_shortlist_search_the_signatures_as_the_setting_compares_them(tmp_path, norm):
    """Joint's ranking, and so the shortlist that Joint + re-rank re-ranks, is the exact
    nearest-neighbour order of the signatures as `joint_signature_norm` compares them."""
    from evaluation_util import FakeEmbedder, write_pair

    from radar2lidar.evaluation.knn import knn
    from radar2lidar.pipelines.descriptors import DescriptorBank, load_sessions
    from radar2lidar.pipelines.evaluate import run_tasks

    class RawEmbedder(FakeEmbedder):  # signatures of uneven length and level, as trained
        def signatures(self, images, modality):
            sig = super().signatures(images, modality)
            level = 1 + np.arange(len(sig), dtype=np.float32)[:, None] % 7
            return sig * level + 0.3 * level * (np.arange(sig.shape[1]) == dc_position(32))

    db, q = load_sessions(*write_pair(tmp_path))
    embedder = RawEmbedder("joint")
    bank = DescriptorBank({"database": db, "query": q}, {"joint": embedder},
                          joint_signature_norm=norm)  # fmt: skip
    cfg = EvaluationConfig(tasks=("R2L",), joint_signature_norm=norm)
    got = run_tasks(bank, cfg, with_pr=False, methods=("joint",))["joint"]["R2L"].ranking
    q_sig = embedder.signatures(q.images("radar"), "radar")
    db_sig = embedder.signatures(db.images("lidar"), "lidar")
    k = got.shape[1]
    _, want = knn(compared_signatures(db_sig, norm), compared_signatures(q_sig, norm), k,
                  backend="numpy")  # fmt: skip
    np.testing.assert_array_equal(got, want)
    _, raw = knn(db_sig, q_sig, k, backend="numpy")
    assert (got[:, 0] == raw[:, 0]).all() == (norm == "raw")  # the setting changes the answer
