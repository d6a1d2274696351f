"""Networks trained apart as one model (`model.ensemble`): trained as the runs their seeds give
alone, joined into one checkpoint, and read as one embedder by every consumer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from training_util import tiny_config, write_prepared_sessions

from radar2lidar.config import EvaluationConfig, ModelConfig
from radar2lidar.errors import DatasetError
from radar2lidar.evaluation.density import signature_shortlist
from radar2lidar.evaluation.member_shortlist import interleaved
from radar2lidar.evaluation.retrieval import Retrieval
from radar2lidar.inference.embedder import load_embedder, load_signatures, save_signatures
from radar2lidar.model.checkpoint import MODEL_FILE, latest_checkpoint, save_ensemble_checkpoint
from radar2lidar.pipelines.descriptors import DescriptorBank
from radar2lidar.pipelines.evaluate import run_tasks
from radar2lidar.pipelines.localize import LocalizeOptions, shortlist_length
from radar2lidar.preprocessing.store import load_prepared
from radar2lidar.training.trainer import member_runs, train


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> dict[str, Path]:
    """A two-member run (seeds 3 and 4, model.rerank_candidates 7) and seed 4 trained alone."""
    root = tmp_path_factory.mktemp("ensemble")
    data = write_prepared_sessions(root / "data", frames_per_session=40)
    two = tiny_config(
        "joint", "model.members=2", "training.seed=3", "model.rerank_candidates=7",
        "model.signature_norm=unit",
    )  # fmt: skip
    alone = tiny_config("joint", "training.seed=4", "model.signature_norm=unit")
    return {
        "ensemble": train(two, data, root / "two", progress=False),
        "alone": train(alone, data, root / "alone", progress=False),
        "data": data,
    }


def test_each_member_is_the_run_its_seed_gives_alone(trained):
    first, second = member_runs(load_embedder(trained["ensemble"]).config, trained["ensemble"])
    assert (first.name, second.name) == ("seed_3", "seed_4")
    runs = {"first": first, "second": second, "alone": trained["alone"]}
    weights = {
        name: load_file(str(latest_checkpoint(run) / MODEL_FILE)) for name, run in runs.items()
    }
    joined = load_file(str(latest_checkpoint(trained["ensemble"]) / MODEL_FILE))
    assert weights["second"].keys() == weights["alone"].keys()
    assert all(torch.equal(weights["second"][k], weights["alone"][k]) for k in weights["alone"])
    assert not all(torch.equal(weights["first"][k], weights["alone"][k]) for k in weights["alone"])
    for k, member in enumerate(("first", "second")):
        assert all(torch.equal(joined[f"members.{k}.{n}"], v) for n, v in weights[member].items())
    assert len(joined) == 2 * len(weights["alone"])


def test_the_ensemble_is_its_members_side_by_side(trained):
    """Signatures: the members' joined, each / sqrt(2), unit length again; embeddings: theirs
    stacked along the rings. What an empty batch gives has the same shapes."""
    ensemble = load_embedder(trained["ensemble"], "cpu")
    runs = member_runs(ensemble.config, trained["ensemble"])
    members = [load_embedder(run, "cpu") for run in runs]
    images = np.random.default_rng(0).random((5, *ensemble.shape), dtype=np.float32)
    for modality in ("radar", "lidar"):
        embeddings, signatures = ensemble.embeddings_and_signatures(images, modality)
        parts = [m.embeddings_and_signatures(images, modality) for m in members]
        np.testing.assert_allclose(embeddings, np.concatenate([e for e, _ in parts], axis=1))
        want = np.concatenate([s for _, s in parts], axis=1) / np.sqrt(2)
        np.testing.assert_allclose(signatures, want, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(np.linalg.norm(signatures, axis=1), 1.0, rtol=1e-5)
        np.testing.assert_array_equal(ensemble.signatures(images, modality), signatures)
    assert ensemble.members == 2 and ensemble.embedding_shape == (2 * ensemble.shape[0], 120)
    assert ensemble.embeddings(images[:0], "radar").shape == (0, *ensemble.embedding_shape)
    assert ensemble.signatures(images[:0], "radar").shape == (0, 2 * 32 * 32)


def test_the_models_own_rerank_length_holds_unless_the_settings_give_one(trained):
    ensemble = load_embedder(trained["ensemble"], "cpu")
    assert EvaluationConfig().rerank_length(ensemble.config.model) == 7
    assert EvaluationConfig(rerank_candidates=30).rerank_length(ensemble.config.model) == 30
    assert EvaluationConfig().rerank_length(None) == ModelConfig().rerank_candidates == 100
    signature = LocalizeOptions(shortlist="signature")
    assert shortlist_length(signature, EvaluationConfig(), ensemble) == 7
    assert shortlist_length(signature, EvaluationConfig(), None) == 100
    assert shortlist_length(LocalizeOptions(), EvaluationConfig(), ensemble) == 50  # coarse


def test_an_ensembles_rerank_takes_its_members_order_of_the_joined_pool(trained):
    """Joint + re-rank re-ranks the first 7 (the model's length) of the members' own orders
    of the joined signature's nearest places, interleaved; Joint keeps the joined order."""
    db, q = (load_prepared(p) for p in trained["data"][:2])
    bank = DescriptorBank(
        {"database": db, "query": q}, {"joint": load_embedder(trained["ensemble"])}
    )
    cfg = EvaluationConfig(tasks=("R2L",), density_neighbours=0, rerank_scan_context_weight=0)
    got = run_tasks(bank, cfg, query_session="query", methods=("joint", "joint_rerank"))
    db_sig, q_sig = (
        bank.get("joint", s, m) for s, m in (("database", "lidar"), ("query", "radar"))
    )
    orders = []
    for cols in np.split(np.arange(db_sig.shape[1]), 2):  # the pool is all 40 places here
        d = np.linalg.norm(db_sig[None, :, cols] - q_sig[:, None, cols], axis=2)
        orders.append(Retrieval(np.argsort(d, axis=1, kind="stable"), d.astype(np.float32)))
    head = interleaved(orders).ranking[:, :7]
    reranked = got["joint_rerank"]["R2L"].ranking[:, :7]
    assert all(set(a) == set(b) for a, b in zip(reranked, head, strict=True))
    joined = signature_shortlist(db_sig, q_sig, 25, cfg)
    np.testing.assert_array_equal(got["joint"]["R2L"].ranking, joined.ranking)
    assert any(set(a) != set(b) for a, b in zip(head, joined.ranking[:, :7], strict=True))


def test_a_signature_bank_of_an_ensemble_records_its_members(trained, tmp_path):
    ensemble = load_embedder(trained["ensemble"], "cpu")
    images = np.random.default_rng(1).random((4, *ensemble.shape), dtype=np.float32)
    sigs = {"radar": ensemble.signatures(images, "radar"),
            "lidar": ensemble.signatures(images, "lidar"),
            "poses": np.zeros((4, 3)), "timestamps": np.arange(4)}  # fmt: skip
    path = tmp_path / "bank.npz"
    save_signatures(path, sigs, "joint", "drive", 32, ensemble.members)
    bank = load_signatures(path)
    assert bank["radar"].shape == (4, 2048) and int(bank["members"]) == 2
    save_signatures(path, sigs, "joint", "drive", 32)  # says one member: 1,024 values
    with pytest.raises(DatasetError, match=r"radar is float32 \[4, 2048\], expected floats \[4, 1"):
        load_signatures(path)


def test_members_that_stopped_at_different_epochs_are_not_joined(trained, tmp_path):
    cfg = load_embedder(trained["ensemble"]).config
    short = train(
        tiny_config("joint", "training.epochs=1"),
        write_prepared_sessions(tmp_path / "data", frames_per_session=40),
        tmp_path / "short",
        progress=False,
    )
    with pytest.raises(DatasetError, match="different epochs"):
        save_ensemble_checkpoint(tmp_path / "joined", [trained["alone"], short], cfg)
    with pytest.raises(DatasetError, match="no finished checkpoint"):
        save_ensemble_checkpoint(tmp_path / "joined", [trained["alone"], tmp_path / "none"], cfg)
    assert not (tmp_path / "joined" / "checkpoints" / "epoch_0002").exists()


def test_the_onnx_graph_of_an_ensemble_is_its_embedder(trained, tmp_path):
    """`radar2lidar export` of a two-member run: onnxruntime gives the embedder's [N, 2,048]
    signatures and [N, 80, 120] embeddings, and the file says it holds two members."""
    for name in ("onnx", "onnxscript", "onnxruntime"):
        pytest.importorskip(name)
    import onnx
    from typer.testing import CliRunner

    from radar2lidar.cli.main import app
    from radar2lidar.inference.onnx_export import INPUT, OUTPUTS, TOLERANCE, onnx_session

    path = tmp_path / "two.onnx"
    result = CliRunner().invoke(app, ["export", str(trained["ensemble"]), "--onnx", str(path)])
    assert result.exit_code == 0, result.output
    assert "[batch, 2048]" in " ".join(result.output.split())
    meta = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert meta["members"] == "2"
    embedder = load_embedder(trained["ensemble"], "cpu")
    images = np.random.default_rng(2).random((3, *embedder.shape), dtype=np.float32)
    signature, embedding = onnx_session(path.read_bytes()).run(list(OUTPUTS), {INPUT: images})
    want_embedding, want_signature = embedder.embeddings_and_signatures(images, "radar")
    assert signature.shape == (3, 2048) and embedding.shape == (3, 80, 120)
    np.testing.assert_allclose(signature, want_signature, atol=TOLERANCE)
    np.testing.assert_allclose(embedding, want_embedding, atol=TOLERANCE)


def test_a_run_may_change_its_rerank_length_but_not_what_shapes_its_weights(trained, tmp_path):
    """model.rerank_candidates says how a model is used: a run's config may change it without
    retraining (as an ensemble's member runs do), and its weights still load."""
    import shutil

    import yaml

    run = shutil.copytree(trained["alone"], tmp_path / "run")
    saved = yaml.safe_load((run / "config.yaml").read_text())
    saved["model"]["rerank_candidates"] = 9
    (run / "config.yaml").write_text(yaml.safe_dump(saved))
    assert EvaluationConfig().rerank_length(load_embedder(run).config.model) == 9
    saved["model"]["signature_norm"] = "raw"
    (run / "config.yaml").write_text(yaml.safe_dump(saved))
    with pytest.raises(DatasetError, match="trained with model settings"):
        load_embedder(run)


def test_the_train_command_trains_an_ensemble(tmp_path):
    from typer.testing import CliRunner

    from radar2lidar.cli.main import app

    data = write_prepared_sessions(tmp_path / "data", frames_per_session=30)
    tiny = ["model.base_channels=4", "training.batch_size=4", "training.triplets_per_epoch=8",
            "training.epochs=1", "training.num_threads=1", "model.members=2"]  # fmt: skip
    args = ["train", "--preset", "cpu", "--out", str(tmp_path / "run"), "--no-progress"]
    for path in data:
        args += ["--train", str(path)]
    for item in tiny:
        args += ["--set", item]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "2 members" in result.output
    assert load_embedder(tmp_path / "run").members == 2
    assert {p.name for p in (tmp_path / "run" / "members").iterdir()} == {"seed_0", "seed_1"}
