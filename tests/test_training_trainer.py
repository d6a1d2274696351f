"""Training runs end to end for every method, resumes exactly, and refuses unsafe reuse."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from training_util import tiny_config, write_prepared_sessions
from typer.testing import CliRunner

from radar2lidar.cli.main import app
from radar2lidar.errors import ConfigError
from radar2lidar.inference.embedder import load_embedder
from radar2lidar.model.checkpoint import MODEL_FILE, latest_checkpoint
from radar2lidar.training.trainer import train


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> list[Path]:
    return write_prepared_sessions(tmp_path_factory.mktemp("data"), frames_per_session=40)


def _weights(run: Path) -> dict:
    return load_file(str(latest_checkpoint(run) / MODEL_FILE))


@pytest.mark.parametrize(
    "recipe",
    [
        [],
        [
            "training.mining=batch-hard",
            "training.radar_augment.enabled=true",
            "training.precision=bfloat16",
        ],
        ["training.memory_frames=16"],
    ],
    ids=["paper", "batch-hard+augment+bfloat16", "memory"],
)
def test_resume_is_exact(data, tmp_path, recipe):
    cfg = tiny_config("joint", *recipe)
    straight = train(cfg, data, tmp_path / "a", progress=False)
    train(tiny_config("joint", "training.epochs=1", *recipe), data, tmp_path / "b", progress=False)
    resumed = train(cfg, data, tmp_path / "b", resume=True, progress=False)
    wa, wb = _weights(straight), _weights(resumed)
    assert wa.keys() == wb.keys()
    assert all((wa[k] == wb[k]).all() for k in wa)
    state = json.loads((latest_checkpoint(resumed) / "state.json").read_text())
    assert state["epoch"] == 2 and len(state["history"]) == 4
    with open(resumed / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    with open(straight / "metrics.csv") as f:
        ref = list(csv.DictReader(f))
    assert [r["loss"] for r in rows] == [r["loss"] for r in ref]
    assert (resumed / "loss_curve.png").stat().st_size > 1000


def test_memory_changes_the_training_and_needs_batch_hard(data, tmp_path):
    """The memory's negatives reach the loss from memory_start_epoch on, and not before."""
    plain = train(tiny_config(), data, tmp_path / "plain", progress=False)
    memory = ["training.memory_frames=16", "training.memory_start_epoch=1"]
    run = train(tiny_config("joint", *memory), data, tmp_path / "memory", progress=False)

    def losses(r: Path) -> list[str]:
        with open(r / "metrics.csv") as f:
            return [row["loss"] for row in csv.DictReader(f)]

    assert losses(run)[:3] == losses(plain)[:3]  # epoch 0 without it, then an empty memory
    assert losses(run)[3] != losses(plain)[3]  # the memory holds step 3's batch by step 4
    nothing_far = [*memory, "training.memory_negative_radius=1e12"]  # no remembered negative
    far = train(tiny_config("joint", *nothing_far), data, tmp_path / "far", progress=False)
    assert losses(far) == losses(plain)
    with pytest.raises(ConfigError, match="memory_frames needs"):
        tiny_config("joint", "training.mining=paper", "training.memory_frames=16")


def test_refuses_to_overwrite_and_checks_resume_config(data, tmp_path):
    run = train(tiny_config("joint", "training.epochs=1"), data, tmp_path / "r", progress=False)
    with pytest.raises(ConfigError, match="--resume"):
        train(tiny_config(), data, run, progress=False)
    with pytest.raises(ConfigError, match="margin"):
        train(tiny_config("joint", "training.margin=2.0"), data, run, resume=True, progress=False)
    with pytest.raises(ConfigError, match="different training data"):
        train(tiny_config(), [data[0]], run, resume=True, progress=False)


@pytest.mark.parametrize(
    ("method", "variant"),
    [("joint", "separate"), ("joint", "separate-transform"), ("disco-radar", "shared"),
     ("disco-lidar", "shared")],
)  # fmt: skip
def test_methods_and_variants(data, tmp_path, method, variant):
    cfg = tiny_config(method, "training.epochs=1", f"model.variant={variant}")
    run = train(cfg, data, tmp_path / "run", progress=False)
    emb = load_embedder(run)
    assert emb.method == method
    x = np.random.default_rng(0).random((3, 40, 120), dtype=np.float32)
    r, li = emb.signatures(x, "radar"), emb.signatures(x, "lidar")
    assert r.shape == li.shape == (3, 1024) and np.isfinite(r).all()
    separate = method == "joint" and variant != "shared"
    assert separate == (not np.array_equal(r, li))  # one net per sensor only if separate


def test_cli_train_and_embed(data, tmp_path):
    runner = CliRunner()
    run = tmp_path / "run"
    args = ["train", "--preset", "cpu", "--out", str(run), "--method", "disco-lidar",
            "--no-progress", "--set", "model.base_channels=4", "--set", "training.epochs=1",
            "--set", "training.triplets_per_epoch=8", "--set", "training.batch_size=4"]  # fmt: skip
    for p in data:
        args += ["--train", str(p)]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    assert (run / "config.yaml").is_file() and (run / "metrics.csv").is_file()
    out = tmp_path / "sigs.npz"
    r = runner.invoke(app, ["embed", "--checkpoint", str(run), "--prepared", str(data[1]),
                            "--out", str(out), "--batch-size", "16"])  # fmt: skip
    assert r.exit_code == 0, r.output
    z = np.load(out)
    assert z["radar"].shape == z["lidar"].shape == (40, 1024)
    assert z["poses"].shape == (40, 3) and z["timestamps"].dtype == np.int64
    assert str(z["method"]) == "disco-lidar"
    r = runner.invoke(app, ["embed", "--checkpoint", str(tmp_path), "--prepared", str(data[1]),
                            "--out", str(out)])  # fmt: skip
    assert r.exit_code == 2 and "no finished" in r.output
    r = runner.invoke(app, args[:-2] + ["--method", "nope"])
    text = " ".join(r.output.split())
    assert r.exit_code == 2 and "'nope' is not one of" in text, r.output  # a usage error
    assert isinstance(r.exception, SystemExit) and "Traceback" not in r.output  # not a crash


@pytest.mark.parametrize("mining", ["paper", "batch-hard"])
def test_joint_training_lowers_held_out_loss(data, tmp_path, mining):
    """Fresh tuples (a seed training never used) score a much lower loss after a short run,
    measured by the paper's triplet loss whichever mining trained the model."""
    import torch

    from radar2lidar.model.network import PlaceNetwork
    from radar2lidar.training.sampling import TupleSampler
    from radar2lidar.training.trainer import load_training_data, tuple_loss

    cfg = tiny_config("joint", "model.base_channels=8", "training.batch_size=8",
                      "training.triplets_per_epoch=96", "training.epochs=1",
                      f"training.mining={mining}")  # fmt: skip
    paper_loss = cfg.model_copy(deep=True)
    paper_loss.training.mining = "paper"
    frames = load_training_data(data, torch.device("cpu"))
    held_out = TupleSampler(frames.poses, cfg.training).sample(64, np.random.default_rng(999))

    def loss_of(net: PlaceNetwork) -> float:
        with torch.no_grad():
            return float(tuple_loss(net.eval(), frames, held_out, paper_loss))

    torch.manual_seed(cfg.training.seed)
    before = loss_of(PlaceNetwork(cfg.model))
    after = loss_of(load_embedder(train(cfg, data, tmp_path / "run", progress=False)).network)
    print(f"held-out joint loss: {before:.3f} untrained -> {after:.3f} after 12 steps")
    assert after < 0.5 * before


def test_worlds_keep_separate_places_apart(data):
    """Two sequences of one place give positives across them; as two worlds they give none."""
    from radar2lidar.training.sampling import TupleSampler
    from radar2lidar.training.trainer import load_training_data

    tc = tiny_config().training
    cpu = torch.device("cpu")
    one = load_training_data(data, cpu)
    apart = load_training_data(data, cpu, worlds=list(range(len(data))))
    n0 = len(one.poses[0])

    def crossing(d) -> int:
        """Positive pairs whose frames lie in different sequences."""
        s = TupleSampler(d.poses, tc)
        ends = np.cumsum([len(p) for p in d.poses])
        anchor = np.repeat(np.arange(len(s.pos_ptr) - 1), np.diff(s.pos_ptr))
        seq_of = lambda i: np.searchsorted(ends, i, side="right")  # noqa: E731
        return int((seq_of(s.pos_idx) != seq_of(anchor)).sum())

    assert crossing(one) > 0 and crossing(apart) == 0
    pos, _ = apart.place_masks(np.array([0, n0]), tc.positive_radius, tc.negative_radius)
    assert not bool(pos[0, 1])
    with pytest.raises(ConfigError, match="worlds"):
        load_training_data(data, cpu, worlds=[0])


@pytest.fixture(scope="module")
def renders(data, tmp_path_factory) -> list[Path]:
    """Each training sequence with other lidar images: its frames in a second render."""
    import dataclasses

    from radar2lidar.preprocessing.store import load_prepared, save_prepared

    out = tmp_path_factory.mktemp("renders")
    paths = []
    for k, p in enumerate(data):
        seq = load_prepared(p)
        save_prepared(out / p.name, dataclasses.replace(
            seq, lidar_sc=1 - seq.lidar_sc, source_digest=f"render {k}"))  # fmt: skip
        paths.append(out / p.name)
    return paths


def test_map_renders_replace_the_lidar_images_picked(data, renders):
    """A picked frame's lidar image is its render, the others their submaps, however a batch
    is split over ranks; a render must hold its sequence's frames."""
    from radar2lidar.errors import DatasetError
    from radar2lidar.training.trainer import load_training_data

    cpu = torch.device("cpu")
    mixed = load_training_data(data, cpu, map_renders=renders)
    idx, pick = np.array([0, 5, 41, 7]), np.array([True, False, True, False])
    images = mixed.batch(idx, "lidar", map_render=pick)
    for image, i, p in zip(images, idx, pick, strict=True):
        source = mixed.lidar_map_render if p else mixed.lidar
        assert torch.equal(image, source[i].float())
    assert not torch.equal(images[0], mixed.lidar[0].float())
    rows = np.array([1, 2])
    assert torch.equal(mixed.batch(idx, "lidar", rows=rows, map_render=pick), images[rows])
    assert [s["map_render_digest"] for s in mixed.sources] == ["render 0", "render 1"]
    with pytest.raises(DatasetError, match="does not hold the frames"):
        load_training_data(data, cpu, map_renders=renders[::-1])
    with pytest.raises(ConfigError, match="map renders"):
        load_training_data(data, cpu, map_renders=renders[:1])


def test_map_render_share_trains_on_both_renders(data, renders, tmp_path):
    """Share 0 trains exactly as without renders; a share > 0 changes the run, needs the
    renders, and a resume must see the same renders."""
    plain = _weights(train(tiny_config(), data, tmp_path / "plain", progress=False))
    zero = train(tiny_config(), data, tmp_path / "zero", progress=False, map_renders=renders)
    assert all(torch.equal(plain[k], w) for k, w in _weights(zero).items())
    half = tiny_config("joint", "training.map_render_share=0.5")
    run = train(half, data, tmp_path / "half", progress=False, map_renders=renders)
    assert not all(torch.equal(plain[k], w) for k, w in _weights(run).items())
    with pytest.raises(ConfigError, match="map renders"):
        train(half, data, tmp_path / "none", progress=False)
    with pytest.raises(ConfigError, match="different training data"):
        train(half, data, run, resume=True, progress=False, map_renders=data)
