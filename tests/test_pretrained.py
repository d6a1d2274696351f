"""The shipped pretrained model and its recipe: it loads, matches its card and its preset, and
every command that needs a model falls back to it, saying so."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from training_util import write_prepared_sessions
from typer.testing import CliRunner

from radar2lidar.cli.main import app
from radar2lidar.config import load_config
from radar2lidar.errors import DatasetError
from radar2lidar.inference.embedder import load_embedder
from radar2lidar.inference.pretrained import (
    MODEL_CARD,
    PRETRAINED,
    joint_run,
    model_card,
    pretrained_dir,
)
from radar2lidar.model.checkpoint import read_run_config
from radar2lidar.pipelines.pretrain import run_pretraining
from radar2lidar.training.trainer import member_runs


def test_shipped_model_matches_its_card_and_recipe():
    run = pretrained_dir()
    card = model_card(run)
    assert card["preset"] == PRETRAINED and "nothing real" in card["trained_on"]
    assert card["bytes"] <= 20 * 2**20
    cfg, recipe = read_run_config(run), load_config(PRETRAINED, environ={})
    free = {"num_threads"}
    assert cfg.model == recipe.model
    assert cfg.training.model_dump(exclude=free) == recipe.training.model_dump(exclude=free)
    assert cfg.simulation == recipe.simulation and cfg.representation == recipe.representation
    emb = load_embedder(run)
    x = np.random.default_rng(0).random((2, 40, 120), dtype=np.float32)
    assert emb.method == "joint" and np.isfinite(emb.signatures(x, "radar")).all()


def test_one_pass_gives_the_embeddings_and_signatures_of_two():
    emb = load_embedder(pretrained_dir())
    images = np.random.default_rng(0).random((5, *emb.shape)).astype(np.float32)
    e, s = emb.embeddings_and_signatures(images, "radar")
    np.testing.assert_array_equal(e, emb.embeddings(images, "radar"))
    np.testing.assert_array_equal(s, emb.signatures(images, "radar"))


def test_damaged_model_is_refused(tmp_path):
    copy = shutil.copytree(pretrained_dir(), tmp_path / "copy")
    card = json.loads((copy / MODEL_CARD).read_text())
    weights = copy / card["weights"]
    data = bytearray(weights.read_bytes())
    data[-1] ^= 0xFF
    weights.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match="SHA-256"):
        model_card(copy)
    (copy / MODEL_CARD).write_text("{")
    with pytest.raises(DatasetError, match="model_card.json"):
        model_card(copy)


def test_joint_run_defaults_to_the_shipped_model_and_says_so(tmp_path):
    said: list[str] = []
    assert joint_run(tmp_path, (40, 120), said.append) == tmp_path and not said
    assert joint_run(None, (40, 120), said.append) == pretrained_dir()
    assert "shipped pretrained model" in said[-1]
    assert joint_run(None, (20, 120), said.append) is None and "left out" in said[-1]


def test_cli_embed_and_evaluate_use_the_shipped_model(tmp_path):
    db, q = write_prepared_sessions(tmp_path / "data", frames_per_session=30)[:2]
    runner = CliRunner()
    r = runner.invoke(app, ["embed", "--prepared", str(q), "--out", str(tmp_path / "s.npz")])
    assert r.exit_code == 0, r.output
    assert "shipped pretrained model" in r.output and (tmp_path / "s.npz").is_file()
    r = runner.invoke(app, ["evaluate", "--database", str(db), "--query", str(q), "--out",
                            str(tmp_path / "res"), "--no-progress", "--no-figures"])  # fmt: skip
    assert r.exit_code == 0, r.output
    methods = json.loads((tmp_path / "res" / "metrics.json").read_text())["results"]
    assert {"joint", "joint_rerank", "joint_exhaustive"} <= set(methods)


def test_pretrain_recipe_end_to_end_and_resumes(tmp_path):
    """`radar2lidar pretrain`, shrunk: two towns, each its own world, exported and resumable,
    its lidar images in both renders."""
    tiny = ["simulation.towns=2", "simulation.sessions=2", "simulation.route_length=150",
            "model.base_channels=4", "training.epochs=1", "training.batch_size=4",
            "training.triplets_per_epoch=8", "training.num_threads=1",
            "training.map_render_share=0.5"]  # fmt: skip
    args = ["pretrain", "--out", str(tmp_path), "--quiet"]
    for o in tiny:
        args += ["--set", o]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    exported = tmp_path / PRETRAINED
    card = model_card(exported)
    assert "2 simulated towns" in card["trained_on"] and card["sha256"][:16] in r.output
    assert card["command"].endswith(f"--config {tmp_path / 'config.yaml'}")  # not the preset
    assert load_embedder(exported).method == "joint"
    assert load_embedder(exported).members == 2  # the preset's: seeds 0 and 1
    member = member_runs(read_run_config(exported), tmp_path / "run")[1]
    sources = json.loads((member / "run.json").read_text())["sources"]
    assert [s["world"] for s in sources] == [0, 0, 1, 1]
    assert len({s["map_render_digest"] for s in sources}) == 4
    _assert_renders_show_their_places(tmp_path / "prepared", tmp_path / "map_renders")
    cfg = load_config(PRETRAINED, overrides=tiny, environ={})
    again = run_pretraining(tmp_path, cfg, progress=False, log=lambda s: None)
    assert again["sha256"] == card["sha256"]  # resumed: nothing retrained


def _assert_renders_show_their_places(prepared: Path, renders: Path) -> None:
    """Each map render overlaps its own frame's simulated submap more than other frames'."""
    from radar2lidar.preprocessing.store import load_prepared

    for path in sorted(prepared.glob("town_*/session_*.npz")):
        submaps = load_prepared(path).lidar_sc.astype(bool)
        render = load_prepared(renders / path.relative_to(prepared)).lidar_sc.astype(bool)
        assert render.any(axis=(1, 2)).all(), path

        def overlap(a, b):
            return ((a & b).sum((1, 2)) / np.maximum((a | b).sum((1, 2)), 1)).mean()

        shifted = np.roll(submaps, len(submaps) // 2, axis=0)
        assert overlap(render, submaps) > 1.5 * overlap(render, shifted), path
