"""Checkpoints load back exactly, and bad or mismatched files get clear errors, never code."""

from __future__ import annotations

import json
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from training_util import tiny_config, write_prepared_sessions

from radar2lidar.errors import DatasetError
from radar2lidar.inference.embedder import load_embedder
from radar2lidar.model.checkpoint import MODEL_FILE, latest_checkpoint, load_weights
from radar2lidar.model.network import PlaceNetwork
from radar2lidar.model.signature import fft_signature
from radar2lidar.training.trainer import train


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("ckpt")
    paths = write_prepared_sessions(tmp, frames_per_session=40)
    return train(tiny_config(), paths, tmp / "run", progress=False)


def test_roundtrip_signatures(run):
    emb = load_embedder(run, "cpu")
    x = np.random.default_rng(0).random((5, 40, 120), dtype=np.float32)
    sig = emb.signatures(x, "radar")
    assert sig.shape == (5, 1024) and sig.dtype == np.float32
    # batch size does not matter in eval mode, and signatures are the embeddings' FFT
    tol = 1e-4 * float(sig.max())
    np.testing.assert_allclose(emb.signatures(x, "radar", batch_size=2), sig, atol=tol)
    ref = fft_signature(torch.from_numpy(emb.embeddings(x, "radar"))).numpy()
    np.testing.assert_allclose(ref, sig, atol=tol)
    # the shared network serves both sensors with the same weights
    np.testing.assert_array_equal(emb.signatures(x, "lidar"), sig)
    with pytest.raises(ValueError, match="modality"):
        emb.signatures(x, "sonar")
    with pytest.raises(ValueError, match="40, 120"):
        emb.signatures(x[:, :20], "radar")


def test_width_mismatch_names_file(run):
    weights = latest_checkpoint(run) / MODEL_FILE
    with pytest.raises(DatasetError, match="base_channels") as e:
        load_weights(weights, PlaceNetwork(tiny_config("joint", "model.base_channels=8").model))
    assert str(weights) in str(e.value)


def test_variant_mismatch_names_file(run):
    weights = latest_checkpoint(run) / MODEL_FILE
    net = PlaceNetwork(tiny_config("joint", "model.variant=separate").model)
    with pytest.raises(DatasetError, match="variant") as e:
        load_weights(weights, net)
    assert str(weights) in str(e.value)


def test_config_disagreeing_with_weights(run, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    tiny_config("joint", "model.base_channels=8").save(copy / "config.yaml")
    with pytest.raises(DatasetError, match="model settings"):
        load_embedder(copy)


class _Boom:
    def __reduce__(self):
        return (Path("/tmp/radar2lidar_pickle_ran").touch, ())


def test_pickle_is_never_executed(run, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    weights = latest_checkpoint(copy) / MODEL_FILE
    weights.write_bytes(pickle.dumps(_Boom()))
    marker = Path("/tmp/radar2lidar_pickle_ran")
    marker.unlink(missing_ok=True)
    with pytest.raises(DatasetError, match="safetensors") as e:
        load_embedder(copy)
    assert str(weights) in str(e.value)
    assert not marker.exists()


def test_not_a_run(tmp_path):
    with pytest.raises(DatasetError, match="no finished checkpoint"):
        load_embedder(tmp_path)


def _run_copy(run: Path, tmp_path: Path) -> tuple[Path, Path]:
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    return copy, latest_checkpoint(copy) / MODEL_FILE


def test_torch_pickles_are_refused_by_name_and_by_content(run, tmp_path):
    pt = tmp_path / "model.pt"
    torch.save({"w": torch.zeros(2)}, pt)
    with pytest.raises(DatasetError, match="never unpickles") as e:
        load_embedder(pt)
    assert str(pt) in str(e.value)
    copy, weights = _run_copy(run, tmp_path)
    shutil.copyfile(pt, weights)  # a torch.save zip under the safetensors name
    with pytest.raises(DatasetError, match="never unpickles"):
        load_embedder(copy)


def test_safetensors_that_do_not_fit_are_refused_before_loading(run, tmp_path):
    from safetensors.torch import load_file, save_file

    copy, weights = _run_copy(run, tmp_path)
    tensors = load_file(str(weights))
    save_file({k: v.double() if v.is_floating_point() else v for k, v in tensors.items()},
              str(weights))  # fmt: skip
    with pytest.raises(DatasetError, match="is F64, the model expects F32"):
        load_embedder(copy)
    weights.write_bytes((2**40).to_bytes(8, "little") + b"{}")  # declares a 1 TB header
    with pytest.raises(DatasetError, match="not a readable safetensors"):
        load_embedder(copy)
    header = b'{"w":{"dtype":"F32","shape":[1000000],"data_offsets":[0,4000000]}}'
    weights.write_bytes(len(header).to_bytes(8, "little") + header + b"\0" * 16)  # too short
    with pytest.raises(DatasetError, match="not a readable safetensors"):
        load_embedder(copy)


def test_model_settings_in_the_metadata(run, tmp_path):
    """Settings added after weights were saved take their defaults; unreadable ones are named."""
    from safetensors import safe_open
    from safetensors.torch import load_file, save_file

    copy, weights = _run_copy(run, tmp_path)
    with safe_open(str(weights), framework="pt") as f:
        meta = f.metadata()
    tensors = load_file(str(weights))
    older = {k: v for k, v in json.loads(meta["model_config"]).items() if k != "radar_input"}
    save_file(tensors, str(weights), {**meta, "model_config": json.dumps(older)})
    assert load_embedder(copy, "cpu").network.radar_input == "as_prepared"
    save_file(tensors, str(weights), {**meta, "model_config": '{"base_channels": -4}'})
    with pytest.raises(DatasetError, match="unreadable model settings") as e:
        load_embedder(copy, "cpu")
    assert str(weights) in str(e.value)
