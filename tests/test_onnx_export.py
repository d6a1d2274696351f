"""ONNX export: onnxruntime gives `Embedder`'s own signatures within 1e-4, on random and real
scans, at any batch size; the file passes onnx.checker and says what it serves."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from training_util import tiny_config, write_prepared_sessions
from typer.testing import CliRunner

from radar2lidar.cli.main import app
from radar2lidar.inference.embedder import load_embedder
from radar2lidar.inference.onnx_export import (
    INPUT,
    OUTPUTS,
    TOLERANCE,
    SignatureGraph,
    served_modalities,
)
from radar2lidar.inference.pretrained import pretrained_dir
from radar2lidar.model.signature import dft_signature, fft_signature, low_frequency_dft
from radar2lidar.training.trainer import train

runner = CliRunner()


@pytest.fixture(scope="module")
def onnx_extra():
    for name in ("onnx", "onnxscript", "onnxruntime"):
        pytest.importorskip(name)


def export(*args: str, code: int = 0) -> str:
    """What `radar2lidar export ARGS` said, one line (rich wraps it), after exiting with `code`."""
    r = runner.invoke(app, ["export", *args])
    said = " ".join(r.output.split())
    assert r.exit_code == code, said
    return said


def session(path: Path):
    import onnxruntime as ort

    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def run_onnx(session, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    signature, embedding = session.run(list(OUTPUTS), {INPUT: images})
    return signature, embedding


@pytest.fixture(scope="module")
def shipped(onnx_extra, tmp_path_factory) -> tuple[Path, object, object]:
    """The shipped pretrained model, exported by the command with no RUN."""
    path = tmp_path_factory.mktemp("onnx") / "sim2real.onnx"
    out = export("--onnx", str(path))
    assert "shipped pretrained model" in out and "max |onnxruntime - PyTorch|" in out
    assert sorted(p.name for p in path.parent.iterdir()) == ["sim2real.onnx"]  # no temporaries
    return path, session(path), load_embedder(pretrained_dir(), "cpu")


@pytest.mark.parametrize(("rings", "sectors", "size"), [(40, 120, 32), (33, 65, 31), (8, 16, 8)])
def test_dft_signature_is_the_fft_signature(rings, sectors, size):
    embedding = torch.randn(3, 1, rings, sectors)
    left, right = low_frequency_dft(rings, sectors, size)
    got = dft_signature(embedding, left, right)
    np.testing.assert_allclose(got, fft_signature(embedding, size), atol=1e-5)
    with pytest.raises(ValueError, match="exceeds"):
        low_frequency_dft(rings, sectors, rings + 1)


def test_shipped_model_matches_pytorch_on_random_images(shipped):
    import onnx

    path, onnx_session, embedder = shipped
    model = onnx.load(str(path))
    onnx.checker.check_model(model, full_check=True)
    ops = {node.op_type for node in model.graph.node}
    assert "Conv" in ops and not ops & {"DFT", "ScatterND"}  # portable, and no slow edge sums
    batch = model.graph.input[0].type.tensor_type.shape.dim[0]
    assert batch.dim_param and not batch.dim_value  # dynamic, named
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["modalities"] == "radar,lidar" and meta["method"] == "joint"
    assert json.loads(meta["representation"])["rings"] == embedder.shape[0]
    card = json.loads((pretrained_dir() / "model_card.json").read_text())
    assert meta["weights_sha256"] == card["sha256"]
    rng = np.random.default_rng(1)
    for n in (1, 3, 9):  # other batch sizes than the one traced (2)
        images = rng.random((n, *embedder.shape), dtype=np.float32)
        images[0] = rng.random(embedder.shape) < 0.1  # a lidar-like binary image too
        signature, embedding = run_onnx(onnx_session, images)
        assert signature.shape == (n, embedder.network.signature_dim)
        assert signature.dtype == np.float32
        want = embedder.signatures(images, "radar")
        np.testing.assert_allclose(signature, want, rtol=0, atol=TOLERANCE)
        np.testing.assert_allclose(embedding, embedder.embeddings(images, "radar"), atol=TOLERANCE)
        assert np.abs(want).max() > 100 * TOLERANCE  # the comparison has something to compare


def test_shipped_model_matches_pytorch_on_real_oxford_scans(shipped, oxford_partial):
    from radar2lidar.datasets.oxford import OxfordSequence
    from radar2lidar.preprocessing.polar_images import quantise, radar_scan_context

    _, onnx_session, embedder = shipped
    seq = OxfordSequence(oxford_partial, lidar="none")
    rep = embedder.config.representation
    # as `benchmark real` makes them, and the prepared store reads them back: uint8 / 255
    scans = [quantise(radar_scan_context(seq.radar(i), rep)) for i in range(len(seq))]
    images = np.stack(scans).astype(np.float32) / 255.0
    assert len(images) == 11 and images.std() > 0.01
    signature, embedding = run_onnx(onnx_session, images)
    np.testing.assert_allclose(signature, embedder.signatures(images, "radar"), atol=TOLERANCE)
    np.testing.assert_allclose(embedding, embedder.embeddings(images, "radar"), atol=TOLERANCE)


def test_separate_networks_bake_in_the_sensor_asked_for(onnx_extra, tmp_path):
    """The graph `export` traces computes the asked sensor's signatures (the export of a graph
    is checked end to end on the shipped model; one export fewer keeps this test fast)."""
    paths = write_prepared_sessions(tmp_path, frames_per_session=40)
    cfg = tiny_config("joint", "model.variant=separate")
    run = train(cfg, paths, tmp_path / "run", progress=False)
    assert "--modality radar or --modality lidar" in export(
        str(run), "--onnx", str(tmp_path / "x.onnx"), code=2
    )
    assert not (tmp_path / "x.onnx").exists()
    embedder = load_embedder(run, "cpu")
    assert served_modalities(embedder, "lidar") == ("lidar",)
    images = np.random.default_rng(2).random((4, *embedder.shape), dtype=np.float32)
    with torch.no_grad():
        signature, _ = SignatureGraph(embedder, "lidar")(torch.from_numpy(images))
    np.testing.assert_allclose(signature, embedder.signatures(images, "lidar"), atol=TOLERANCE)
    assert np.abs(signature.numpy() - embedder.signatures(images, "radar")).max() > 0.01


def test_without_the_extra_export_says_how_to_install(monkeypatch, tmp_path):
    for name in ("onnx", "onnxscript", "onnxruntime"):
        monkeypatch.setitem(sys.modules, name, None)  # import fails as if not installed
    said = export("--onnx", str(tmp_path / "m.onnx"), code=2)
    assert "(onnx is not installed): pip install 'radar2lidar[onnx]'" in said
    assert not (tmp_path / "m.onnx").exists()


def test_help_keeps_its_brackets():
    said = " ".join(runner.invoke(app, ["export", "--help"]).output.split())
    assert "[batch, members x 1024]" in said and "pip install 'radar2lidar[onnx]'" in said


def test_bad_run_and_modality_are_clear(onnx_extra, tmp_path):
    said = export(str(tmp_path), "--onnx", str(tmp_path / "m.onnx"), code=2)
    assert f"{tmp_path}: no finished checkpoint" in said
    assert "'sonar' is not one of radar, lidar" in export(
        "--onnx", str(tmp_path / "m.onnx"), "--modality", "sonar", code=2
    )
