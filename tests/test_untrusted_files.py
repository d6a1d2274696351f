"""Signature banks and YAML configs are untrusted input: no pickles, no code, no unknown keys."""

from __future__ import annotations

import numpy as np
import pytest

from radar2lidar.config import load_config
from radar2lidar.errors import ConfigError, DatasetError
from radar2lidar.inference.embedder import load_signatures, save_signatures
from radar2lidar.model.checkpoint import read_run_config


def _bank(n: int = 5, size: int = 4) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {
        "radar": rng.random((n, size * size), dtype=np.float32),
        "lidar": rng.random((n, size * size), dtype=np.float32),
        "poses": rng.random((n, 3)),
        "timestamps": np.arange(n, dtype=np.int64),
    }


def test_a_signature_bank_round_trips(tmp_path):
    f = tmp_path / "s.npz"
    save_signatures(f, _bank(), "joint", "drive", signature_size=4)
    bank = load_signatures(f)
    assert bank["radar"].shape == (5, 16) and str(bank["method"]) == "joint"
    assert int(bank["signature_size"]) == 4


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda b: b.update(radar=b["radar"][:, :9]), "radar is float32 [5, 9], expected floats"),
        (lambda b: b.update(lidar=b["lidar"][:4]), "lidar is float32 [4, 16]"),
        (lambda b: b.update(poses=b["poses"].astype(np.int64)), "poses is int64"),
        (lambda b: b.update(timestamps=np.float32(b["timestamps"])), "timestamps is float32"),
        (lambda b: b.update(timestamps=np.zeros((5, 1), np.int64)), "timestamps have shape"),
        (lambda b: b["radar"].__setitem__((2, 3), np.nan), "radar holds NaN"),
        (lambda b: b.update(signature_size=np.array(3)), "radar is float32 [5, 16], expected"),
        (lambda b: b.update(signature_size=np.array(-2)), "is not an integer in 1..4096"),
        (lambda b: b.update(members=np.array(0)), "members 0 is not an integer in 1..64"),
        (
            lambda b: b.update(members=np.array(2)),
            "radar is float32 [5, 16], expected floats [5, 32]",
        ),
        (lambda b: b.update(method=np.array("nope")), "method 'nope'"),
        (lambda b: b.pop("poses"), "missing ['poses']"),
        (lambda b: b.update(name=np.array([{"a": 1}], dtype=object)), "not a readable"),
    ],
)
def test_a_bad_signature_bank_is_refused_by_name(tmp_path, edit, words):
    f = tmp_path / "s.npz"
    bank = {**_bank(), "method": np.array("joint"), "name": np.array("d"),
            "signature_size": np.array(4)}  # fmt: skip
    edit(bank)
    np.savez(f, **bank)  # an object array is stored as a pickle: never unpickled on load
    with pytest.raises(DatasetError) as e:
        load_signatures(f)
    assert e.value.path == f and words in e.value.problem


def test_a_truncated_bank_is_refused(tmp_path):
    f = tmp_path / "s.npz"
    save_signatures(f, _bank(), "joint", "drive", signature_size=4)
    f.write_bytes(f.read_bytes()[:200])
    with pytest.raises(DatasetError, match="not a readable signature bank"):
        load_signatures(f)


@pytest.mark.parametrize(
    "text",
    [
        "training: !!python/object/apply:os.system ['echo owned']\n",  # code: safe_load refuses
        "training:\n  epochs: 2\n  epoch: 3\n",  # a typo is an unknown key, not ignored
        "surprise:\n  x: 1\n",  # an unknown section
        "training: [1, 2\n",  # not YAML
    ],
)
def test_yaml_configs_load_safely_and_forbid_unknown_keys(tmp_path, text):
    f = tmp_path / "c.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError, match="c.yaml"):
        load_config("cpu", f, environ={})


def test_a_binary_config_and_bad_overrides_are_config_errors(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_bytes(b"\xff\xfe\x00training")
    with pytest.raises(ConfigError, match="c.yaml"):
        load_config("cpu", f, environ={})
    for overrides in (["training.epochs=[1"], ["training=3"], ["training=3", "training.epochs=1"],
                      ["training.epochs.x=1"]):  # fmt: skip
        with pytest.raises(ConfigError, match="override|invalid"):
            load_config("cpu", overrides=overrides, environ={})


def test_a_run_config_is_read_safely(tmp_path):
    (tmp_path / "config.yaml").write_text("model: !!python/name:os.system\n")
    with pytest.raises(DatasetError, match="unreadable run config"):
        read_run_config(tmp_path)
    (tmp_path / "config.yaml").write_text("model:\n  base_channels: 4\n  extra_layer: 1\n")
    with pytest.raises(DatasetError, match="extra_layer"):
        read_run_config(tmp_path)
    (tmp_path / "config.yaml").write_bytes(b"\x80\x81")
    with pytest.raises(DatasetError, match="unreadable run config"):
        read_run_config(tmp_path)
