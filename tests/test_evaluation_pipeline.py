"""The evaluate pipeline end to end on synthetic sessions, its report, CLI and sweeps."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from evaluation_util import FakeEmbedder, landmarks, loop_poses, make_session, write_pair
from typer.testing import CliRunner

import radar2lidar.inference.embedder as embed_mod
from radar2lidar.cli.main import app
from radar2lidar.config import EvaluationConfig, load_config
from radar2lidar.errors import DatasetError
from radar2lidar.pipelines.evaluate import evaluate, load_sessions
from radar2lidar.pipelines.report import markdown_tables
from radar2lidar.pipelines.sweeps import sweep_distance, sweep_training
from radar2lidar.preprocessing.store import load_prepared, save_prepared
from radar2lidar.vocabulary import RERANK_METHODS


@pytest.fixture(scope="module")
def pair(tmp_path_factory) -> tuple[Path, Path]:
    return write_pair(tmp_path_factory.mktemp("sessions"))


@pytest.fixture
def fake_runs(monkeypatch):
    """Run directories named after their method load as FakeEmbedders of that method."""
    monkeypatch.setattr(embed_mod, "load_embedder", lambda p, device=None: FakeEmbedder(p.name))
    return {m: Path("/runs") / m for m in ("joint", "disco-radar", "disco-lidar")}


def test_session_against_itself_is_perfect(pair, fake_runs, tmp_path):
    db, _ = pair
    m = evaluate(
        db,
        db,
        tmp_path,
        EvaluationConfig(),
        progress=False,
        figures=False,
        runs={"joint": fake_runs["joint"]},
    )
    for method in ("scan_context", "joint"):
        for task in ("L2L", "R2R"):
            r = m["results"][method][task]
            assert r["recall@1"] == 1.0 and r["recall@1_matched"] == 1.0, (method, task)
            assert r["top1_max_f1"] == 1.0  # every top-1 right: one threshold accepts them all
    assert "disco" not in m["results"]


@pytest.fixture(scope="module")
def two_laps(tmp_path_factory) -> Path:
    """A query session driving the loop twice, so it holds loops to close."""
    poses = loop_poses(120, laps=2, jitter=0.7, seed=2)
    path = tmp_path_factory.mktemp("laps") / "laps.npz"
    save_prepared(path, make_session(poses, landmarks(0), "two_laps", seed=5))
    return path


def test_evaluate_writes_everything(pair, two_laps, fake_runs, tmp_path):
    db, q = pair[0], two_laps
    cfg = EvaluationConfig(loop_exclusion_frames=10, distance_threshold=5)
    m = evaluate(
        db,
        q,
        tmp_path,
        cfg,
        progress=False,
        loop_closure=True,
        runs={
            "joint": fake_runs["joint"],
            "disco-radar": fake_runs["disco-radar"],
            "disco-lidar": fake_runs["disco-lidar"],
        },
    )
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert set(on_disk["results"]) == {
        "scan_context",
        "scan_context_exhaustive",
        "disco",
        "joint",
        "joint_rerank",
        "joint_exhaustive",
    }
    for method, per in on_disk["results"].items():
        assert set(per) == {"L2L", "R2R", "R2L", "L2R"}
        # the re-ranking scores its candidates per query only
        candidates = {"joint_rerank": cfg.rerank_length()}.get(method, cfg.exhaustive_candidates)
        shortlist = min(candidates, on_disk["database"]["frames"])
        pr_mode = f"top-{shortlist}" if method in RERANK_METHODS else "full"
        for r in per.values():
            assert 0 <= r["recall@1"] <= r["recall@n"][-1] <= 1
            assert r["pr_mode"] == pr_mode and 0 <= r["max_f1"] <= 1
            assert len(r["recall@n"]) == cfg.max_n
    assert set(on_disk["loop_closure"]["joint"]) == {"L2L", "R2R", "R2L", "L2R"}
    # Scan Context's loop closure always searches every frame: it is reported once, exhaustive
    assert "scan_context" not in on_disk["loop_closure"]
    sc_loops = on_disk["loop_closure"]["scan_context_exhaustive"]["L2L"]
    assert sc_loops["frames_with_loop"] == 60  # the whole second lap
    assert sc_loops["detector"]["max_f1"] > 0.6 and sc_loops["detected_correct"] > 30
    for name in m["figures"]:
        assert (tmp_path / name).stat().st_size > 1000, name
    for name in (
        "pr_R2L.png",
        "similarity_joint_R2L.png",
        "matches_scan_context_R2L.png",
        "case_study.png",
        "loops_joint_R2L.png",
    ):
        assert name in m["figures"]
    md = (tmp_path / "results.md").read_text()
    assert "| Method | L2L | R2R | R2L | L2R |" in md
    rows = [line.split(" | ")[0] for line in md.splitlines() if line.startswith("| ")]
    assert rows[1:7] == [
        "| Scan Context (paper: 1 % ring-key candidates)",
        "| Scan Context (exhaustive)",
        "| DiSCO",
        "| Joint",
        "| Joint + re-rank",
        "| Joint + exhaustive re-rank",
    ]


def test_streamed_pr_matches_full_ranking(pair, fake_runs, tmp_path):
    db, q = pair
    full = evaluate(
        db,
        q,
        tmp_path / "a",
        EvaluationConfig(),
        progress=False,
        figures=False,
        runs={"joint": fake_runs["joint"]},
    )
    # a top-k as long as the database streams every pair: the PR must be the full one
    cfg = EvaluationConfig(full_matrix_max_pairs=1, pr_top_k=len(load_prepared(db)))
    streamed = evaluate(
        db,
        q,
        tmp_path / "b",
        cfg,
        progress=False,
        figures=False,
        runs={"joint": fake_runs["joint"]},
    )
    # the re-ranking scores its shortlist in both; every other method streams here
    methods = [m for m, r in full["results"].items() if r["R2L"]["pr_mode"] == "full"]
    assert methods == ["scan_context", "scan_context_exhaustive", "joint"]
    for method in methods:
        a, b = full["results"][method]["R2L"], streamed["results"][method]["R2L"]
        assert b["pr_mode"].startswith("top-") and b["pr_coverage"] == pytest.approx(1.0)
        assert a["recall@n"] == pytest.approx(b["recall@n"])  # ranking does not depend on it
        assert b["auc"] == pytest.approx(a["auc"], abs=1e-9)  # neither lower nor higher
        assert b["max_f1"] == pytest.approx(a["max_f1"], abs=1e-9)
        assert b["pr"]["max_f1_threshold"] == pytest.approx(a["pr"]["max_f1_threshold"], abs=1e-6)


def test_disco_runs_only_where_its_models_are_given(pair, fake_runs, tmp_path):
    db, q = pair
    m = evaluate(
        db,
        q,
        tmp_path,
        EvaluationConfig(),
        progress=False,
        figures=False,
        runs={"disco-radar": fake_runs["disco-radar"]},
    )
    assert set(m["results"]["disco"]) == {"R2R"}
    assert "–" in markdown_tables(m)  # DiSCO's missing tasks are dashes


def test_wrong_run_role_and_bad_inputs_are_clear(pair, fake_runs, tmp_path, monkeypatch):
    db, q = pair
    with pytest.raises(DatasetError, match="given as the disco-radar model"):
        evaluate(
            db,
            q,
            tmp_path,
            EvaluationConfig(),
            progress=False,
            runs={"disco-radar": fake_runs["joint"]},
        )
    small = FakeEmbedder("joint")
    small.shape = (20, 120)
    monkeypatch.setattr(embed_mod, "load_embedder", lambda p, device=None: small)
    with pytest.raises(DatasetError, match=r"trained on \(20, 120\) polar images"):
        evaluate(
            db, q, tmp_path, EvaluationConfig(), progress=False, runs={"joint": fake_runs["joint"]}
        )
    seq = load_prepared(q)
    seq.config = seq.config.model_copy(update={"blank_rings": 2})
    save_prepared(tmp_path / "blank.npz", seq)
    m = evaluate(
        db,
        tmp_path / "blank.npz",
        tmp_path / "w",
        EvaluationConfig(),
        progress=False,
        figures=False,
    )
    assert m["warnings"] == ["representation.blank_rings differs: database 0, query 2"]
    assert "Warning: representation.blank_rings" in (tmp_path / "w" / "results.md").read_text()
    seq = load_prepared(q)
    seq.radar_sc, seq.lidar_sc = seq.radar_sc[:, :20], seq.lidar_sc[:, :20]
    seq.config = seq.config.model_copy(update={"rings": 20})
    save_prepared(tmp_path / "small.npz", seq)
    with pytest.raises(DatasetError, match="small.npz: polar grid"):
        load_sessions(db, tmp_path / "small.npz")


def test_cli_evaluate_and_friendly_error(pair, tmp_path):
    db, q = pair
    runner = CliRunner()
    r = runner.invoke(
        app,
        [
            "evaluate",
            "--database",
            str(db),
            "--query",
            str(q),
            "--out",
            str(tmp_path / "res"),
            "--no-progress",
            "--no-figures",
            "--set",
            "evaluation.distance_threshold=5",
        ],
    )
    assert r.exit_code == 0, r.output
    assert "Scan Context" in r.output and "d = 5 m" in r.output
    assert (tmp_path / "res" / "results.md").is_file()
    assert (tmp_path / "res" / "config.yaml").is_file()
    r = runner.invoke(
        app,
        [
            "evaluate",
            "--database",
            str(db),
            "--query",
            str(q),
            "--out",
            str(tmp_path / "r2l"),
            "--no-progress",
            "--no-figures",
            "--set",
            "evaluation.tasks=[R2L]",
        ],
    )
    assert r.exit_code == 0, r.output
    only = json.loads((tmp_path / "r2l" / "metrics.json").read_text())["results"]
    assert {t for per in only.values() for t in per} == {"R2L"}
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    r = runner.invoke(
        app,
        [
            "evaluate",
            "--database",
            str(bad),
            "--query",
            str(q),
            "--out",
            str(tmp_path / "res2"),
            "--no-progress",
        ],
    )
    assert r.exit_code == 2 and "bad.npz" in r.output


def test_distance_sweep(pair, fake_runs, tmp_path):
    db, q = pair
    rows = sweep_distance(
        db, q, tmp_path, EvaluationConfig(), progress=False, runs={"joint": fake_runs["joint"]}
    )
    assert len(rows) == 10 * 5 * 4  # d = 1..10, Scan Context twice, Joint three ways, four tasks
    with open(tmp_path / "sweep_distance.csv") as f:
        assert len(list(csv.DictReader(f))) == len(rows)
    assert (tmp_path / "sweep_distance.png").stat().st_size > 1000
    for method in ("scan_context", "joint"):
        curve = [r["recall_at_1"] for r in rows if r["method"] == method and r["task"] == "R2L"]
        assert np.all(np.diff(curve) >= 0)  # a looser threshold never loses a hit
    assert curve[-1] > curve[0]


def test_margin_and_variant_sweeps_smoke(pair, tmp_path):
    db, q = pair
    cfg = load_config(
        "cpu",
        overrides=[
            "model.base_channels=2",
            "training.epochs=1",
            "training.triplets_per_epoch=8",
            "training.batch_size=4",
            "training.num_threads=1",
            "training.positive_radius=10",
            "training.negative_radius=20",
        ],
    )
    # queried with the database itself, a same-sensor task is clearly separable: each query's
    # own frame is at distance 0, so any working model scores 1.0, however briefly trained
    rows = sweep_training("margin", cfg, [db, q], db, db, tmp_path, values=[0.5])
    assert {r["task"] for r in rows} == {"L2L", "R2R", "R2L", "L2R"}
    assert all(r["margin"] == 0.5 and 0 <= r["recall_at_1"] <= 1 for r in rows)
    assert {r["task"]: r["recall_at_1"] for r in rows if r["task"] in ("L2L", "R2R")} == {
        "L2L": 1.0,
        "R2R": 1.0,
    }
    assert (tmp_path / "sweep_margin.png").is_file()
    rows = sweep_training(
        "variant", cfg, [db, q], db, q, tmp_path, values=["separate"], progress=False
    )
    assert (tmp_path / "runs" / "variant_separate" / "config.yaml").is_file()
    again = sweep_training(
        "variant", cfg, [db, q], db, q, tmp_path, values=["separate"], progress=False
    )  # a finished run is reused, not retrained
    assert [r["recall_at_1"] for r in again] == [r["recall_at_1"] for r in rows]


def test_long_sessions_stream_loop_closure(pair, two_laps, tmp_path):
    cfg = EvaluationConfig(loop_exclusion_frames=10, distance_threshold=5, tasks=("R2L",))
    big = cfg.model_copy(update={"full_matrix_max_pairs": 1000})
    a, b = (
        evaluate(
            pair[0], two_laps, tmp_path / n, c, progress=False, figures=False, loop_closure=True
        )
        for n, c in (("a", cfg), ("b", big))
    )
    assert a["loop_closure_pr_mode"] == "full" and b["loop_closure_pr_mode"] == "top-1000"
    la = a["loop_closure"]["scan_context_exhaustive"]["R2L"]
    lb = b["loop_closure"]["scan_context_exhaustive"]["R2L"]
    assert la["detector"]["max_f1"] > 0.6
    assert lb["detector"]["max_f1"] == pytest.approx(la["detector"]["max_f1"])
    assert lb["pairs"]["max_f1"] == pytest.approx(la["pairs"]["max_f1"])


def test_scan_context_weight_reorders_the_same_shortlist_by_the_summed_distance(pair):
    """With evaluation.rerank_scan_context_weight set, each re-ranking keeps its shortlist and
    orders it by the embeddings' distance plus the weight times Scan Context's, R2L."""
    from radar2lidar.baselines.scan_context import sc_distance_candidates
    from radar2lidar.evaluation.rerank import shift_search
    from radar2lidar.pipelines.descriptors import DescriptorBank
    from radar2lidar.pipelines.evaluate import run_tasks

    db, q = load_sessions(*pair)
    bank = DescriptorBank({"database": db, "query": q}, {"joint": FakeEmbedder("joint")})
    plain_cfg = EvaluationConfig(tasks=("R2L",), rerank_candidates=20, exhaustive_candidates=20)
    fused_cfg = plain_cfg.model_copy(update={"rerank_scan_context_weight": 3.0})
    plain = run_tasks(bank, plain_cfg, with_pr=False, methods=RERANK_METHODS)
    fused = run_tasks(bank, fused_cfg, with_pr=False, methods=RERANK_METHODS)
    moved = 0
    for method in RERANK_METHODS:
        head, fused_head = (
            plain[method]["R2L"].ranking[:, :20],
            fused[method]["R2L"].ranking[:, :20],
        )
        np.testing.assert_array_equal(np.sort(head, 1), np.sort(fused_head, 1))
        emb, _ = shift_search(q.radar_sc, db.lidar_sc, head)
        sc, _ = sc_distance_candidates(q.radar_sc, db.lidar_sc, head)
        expected = np.take_along_axis(head, np.argmin(emb + 3.0 * sc, axis=1)[:, None], 1)[:, 0]
        np.testing.assert_array_equal(fused_head[:, 0], expected)
        moved += int(np.sum(fused_head[:, 0] != head[:, 0]))
    assert moved > 0  # the weight changed some top-1: the test can tell the two apart


def test_density_reorders_the_signature_shortlist_before_the_re_rank(pair):
    """With evaluation.density_neighbours set, Joint + re-rank shift-searches the first places of
    the signature's ranking rescaled by each place's neighbourhood, not of the plain ranking."""
    from radar2lidar.evaluation.density import place_scales, rescaled_shortlist
    from radar2lidar.evaluation.retrieval import retrieve_descriptors
    from radar2lidar.pipelines.descriptors import DescriptorBank
    from radar2lidar.pipelines.evaluate import run_tasks

    db, q = load_sessions(*pair)
    bank = DescriptorBank({"database": db, "query": q}, {"joint": FakeEmbedder("joint")})
    plain_cfg = EvaluationConfig(
        tasks=("R2L",), rerank_candidates=5, max_n=len(db), density_neighbours=0
    )
    cfg = plain_cfg.model_copy(update={"density_neighbours": 3, "density_pool": 30})
    db_sig, q_sig = bank.get("joint", "database", "lidar"), bank.get("joint", "query", "radar")
    first = retrieve_descriptors(q_sig, db_sig, plain_cfg, with_pr=False)
    expected = rescaled_shortlist(first, place_scales(db_sig, db.poses, 3), 0.5, 30).ranking
    got = run_tasks(bank, cfg, with_pr=False, methods=("joint_rerank",))["joint_rerank"]["R2L"]
    plain = run_tasks(bank, plain_cfg, with_pr=False, methods=("joint_rerank",))
    np.testing.assert_array_equal(np.sort(got.ranking[:, :5], 1), np.sort(expected[:, :5], 1))
    np.testing.assert_array_equal(got.ranking[:, 30:], first.ranking[:, 30:])
    plain_head = plain["joint_rerank"]["R2L"].ranking[:, :5]
    assert (np.sort(plain_head, 1) != np.sort(got.ranking[:, :5], 1)).any()


def test_the_scale_study_builds_a_maps_scales_before_it_times_a_query(pair, monkeypatch):
    """`benchmark real --distractors` times each method's search as a robot runs it; the
    places' neighbourhood scales are the map's, built once, so `build_offline` must leave the
    timed run nothing of them to build (they took 339 ms a query among 10,000 places)."""
    import radar2lidar.evaluation.density as density
    from radar2lidar.pipelines.descriptors import DescriptorBank
    from radar2lidar.pipelines.evaluate import run_tasks
    from radar2lidar.pipelines.real_radar_scale import build_offline

    db, q = load_sessions(*pair)
    bank = DescriptorBank({"database": db, "query": q}, {"joint": FakeEmbedder("joint")})
    cfg = EvaluationConfig(tasks=("R2L",), rerank_candidates=5, density_neighbours=3)
    built, scales = [], density.place_scales
    monkeypatch.setattr(density, "place_scales", lambda *a: built.append(1) or scales(*a))
    build_offline(bank, cfg)
    assert built == [1]
    run_tasks(bank, cfg, with_pr=False, methods=("joint_rerank",))
    assert built == [1]  # the timed search read them
