"""`radar2lidar localize` end to end on tiny simulated maps, and its answers to bad input."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from map_world_util import hand_made_world
from typer.testing import CliRunner

from radar2lidar.cli.main import app
from radar2lidar.config import load_config
from radar2lidar.preprocessing.prepare import prepare_sequence
from radar2lidar.preprocessing.store import load_prepared, save_prepared
from radar2lidar.simulation.api import simulate

FAST = ["simulation.lidar_columns=360"]


def _run(args: list[str]):
    return CliRunner().invoke(app, ["localize", *args, "--no-progress"])


@pytest.fixture(scope="module")
def town(tmp_path_factory) -> dict[str, Path]:
    """Two sessions of a small simulated town, the first prepared as the database."""
    root = tmp_path_factory.mktemp("town")
    cfg = load_config("cpu", None, [*FAST, "simulation.route_length=150", "simulation.sessions=2"])
    sessions = simulate(cfg.simulation, root / "sim", progress=False)
    db = prepare_sequence(sessions[0], root / "prep", cfg.representation, progress=False)
    return {"root": root, "database": db, "query": sessions[1]}


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def localized(town) -> Path:
    """The query drive localised with `--sequence 3` against the prepared database."""
    out = town["root"] / "loc"
    res = _run(
        [str(town["query"]), "--database", str(town["database"]), "--out", str(out),
         "--sequence", "3"]
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    return out


@pytest.mark.slow
def test_localize_a_town_drive_against_a_prepared_database(localized):
    out = localized
    rows = _rows(out / "poses.csv")
    summary = json.loads((out / "summary.json").read_text())
    assert len(rows) == summary["scans"] > 20
    assert [s["stage"] for s in summary["stages"]] == [
        "place and yaw", "sequence 3", "metric refinement"
    ]  # fmt: skip
    place, refined = summary["stages"][0], summary["stages"][-1]
    assert place["recall"]["3"] >= 0.8
    # refinement reaches well below the database spacing on correct places
    assert refined["correct"]["position_error_m"]["median"] < 0.5
    assert refined["correct"]["yaw_error_deg"]["median"] < 1.0
    assert (
        refined["correct"]["position_error_m"]["median"]
        < (place["correct"]["position_error_m"]["median"])
    )
    # the TUM trajectory reads back as the CSV's poses, at the same times
    tum = np.loadtxt(out / "poses.tum")
    xy = np.array([[float(r["x"]), float(r["y"])] for r in rows])
    np.testing.assert_allclose(tum[:, 1:3], xy, atol=1e-3)
    yaw = 2 * np.arctan2(tum[:, 6], tum[:, 7])
    np.testing.assert_allclose(yaw, [float(r["yaw"]) for r in rows], atol=1e-4)
    np.testing.assert_allclose(tum[:, 0] * 1e6, [int(r["timestamp"]) for r in rows], atol=2)
    assert np.loadtxt(out / "truth.tum").shape == tum.shape
    assert set(summary["recall_by_sequence"]) == {"1", "2", "3"}
    for fig in summary["figures"]:
        assert (out / fig).stat().st_size > 1000
    assert (out / "database_map" / "map.yaml").is_file()  # accumulated from the drive's lidar


@pytest.mark.slow
def test_localize_against_a_map_and_route(tmp_path: Path):
    map_yaml, route = hand_made_world(tmp_path)
    cfg = load_config(
        "cpu", None, [*FAST, "simulation.world=map", "simulation.layout=oxford",
                      "simulation.max_frames=30"]
    )  # fmt: skip
    (drive,) = simulate(
        cfg.simulation, tmp_path / "drive", map_yaml=map_yaml, pose_files=[route], progress=False
    )
    out = tmp_path / "loc"
    args = [str(drive), "--map", str(map_yaml), "--route", str(route), "--out", str(out)]
    res = _run(
        [*args, "--stride", "1", "--method", "scan-context", *sum((["--set", o] for o in FAST), [])]
    )
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert "offset" in summary["truth"]  # the simulated drive's poses moved into the map frame
    refined = summary["stages"][-1]
    assert refined["stage"] == "metric refinement"
    # the map is a grid of walls, hard to tell places apart in: what is scored here is that
    # the places found are refined to well below the route's 2 m spacing
    assert refined["recall"]["3"] >= 0.3
    assert refined["correct"]["position_error_m"]["median"] < 0.5
    assert refined["correct"]["yaw_error_deg"]["median"] < 1.0


def test_a_folder_without_radar_is_one_line_naming_it(tmp_path: Path, town):
    empty = tmp_path / "nothing"
    empty.mkdir()
    res = _run([str(empty), "--database", str(town["database"]), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert str(empty) in res.output and "Traceback" not in res.output
    assert not (tmp_path / "o" / "poses.csv").exists()


def test_a_route_off_the_map_fails_before_any_work(tmp_path: Path):
    map_yaml, route = hand_made_world(tmp_path)
    far = np.loadtxt(route) + [5000.0, 0.0, 0.0]
    np.savetxt(tmp_path / "far.txt", far)
    (tmp_path / "q" / "radar").mkdir(parents=True)
    (tmp_path / "q" / "radar" / "1.png").write_bytes(b"")  # never read: the route fails first
    out = tmp_path / "o"
    res = _run(
        [str(tmp_path / "q"), "--map", str(map_yaml), "--route", str(tmp_path / "far.txt"),
         "--out", str(out)]
    )  # fmt: skip
    assert res.exit_code == 2, res.output
    assert "lie on the map" in res.output and "far.txt" in res.output
    assert not (out / "database").exists()


def test_a_database_of_another_representation_is_refused(tmp_path: Path, town):
    seq = load_prepared(town["database"])
    seq.config = seq.config.model_copy(update={"sectors": 60})
    seq.radar_sc, seq.lidar_sc = seq.radar_sc[:, :, ::2], seq.lidar_sc[:, :, ::2]
    other = tmp_path / "other.npz"
    save_prepared(other, seq)
    res = _run([str(town["query"]), "--database", str(other), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert "another representation" in res.output and "sectors 60" in res.output


@pytest.mark.slow
def test_queries_from_elsewhere_are_rejected_not_crashed(tmp_path: Path, town):
    cfg = load_config(
        "cpu", None, [*FAST, "simulation.route_length=120", "simulation.sessions=1",
                      "simulation.seed=7"]
    )  # fmt: skip
    (elsewhere,) = simulate(cfg.simulation, tmp_path / "sim", progress=False)
    out = tmp_path / "o"
    res = _run([str(elsewhere), "--database", str(town["database"]), "--out", str(out),
                "--no-refine"])  # fmt: skip
    assert res.exit_code == 0, res.output
    rows = _rows(out / "poses.csv")
    assert np.mean([r["accepted"] == "1" for r in rows]) < 0.25


def test_each_shortlist_keeps_the_place_the_full_search_picks(tmp_path: Path, town):
    """A short list of 5 places keeps, for nearly every scan, the place that shift-searching
    every place picks; the summary says which shortlist and how long it was."""
    picks = {}
    runs = {
        "all": ["--candidates", "0"],
        "coarse": ["--candidates", "5"],
        "signature": ["--shortlist", "signature", "--candidates", "5"],
    }
    for name, extra in runs.items():
        out = tmp_path / name
        args = [str(town["query"]), "--database", str(town["database"]), "--out", str(out)]
        res = _run([*args, "--no-refine", *extra])
        assert res.exit_code == 0, res.output
        summary = json.loads((out / "summary.json").read_text())
        assert summary["options"]["shortlist"] == ("signature" if name == "signature" else "coarse")
        picks[name] = np.array([int(r["database_index"]) for r in _rows(out / "poses.csv")])
    assert np.mean(picks["coarse"] == picks["all"]) >= 0.95
    assert np.mean(picks["signature"] == picks["all"]) >= 0.8


def test_the_signature_shortlist_searches_as_the_evaluation_settings_say(
    tmp_path: Path, town, monkeypatch
):
    """`--shortlist signature` finds its candidates with `evaluation`'s backend, index and
    probes (`--set`), as `evaluate` does, not with fixed defaults."""
    import radar2lidar.evaluation.knn as knn_module

    seen, knn = [], knn_module.knn
    monkeypatch.setattr(knn_module, "knn", lambda *a, **kw: seen.append(kw) or knn(*a, **kw))
    sets = ["evaluation.backend=kdtree", "evaluation.index_probes=3"]
    res = _run([str(town["query"]), "--database", str(town["database"]), "--out",
                str(tmp_path / "o"), "--no-refine", "--shortlist", "signature",
                *(a for s in sets for a in ("--set", s))])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert seen and all(kw["backend"] == "kdtree" and kw["auto_probes"] == 3 for kw in seen)


def test_the_signature_shortlist_is_rescaled_as_the_evaluation_settings_say(
    tmp_path: Path, town, monkeypatch
):
    """With evaluation.density_neighbours, `--shortlist signature` rescales its candidates by
    the places' neighbourhoods, built once from the database's signatures and poses and cached
    under OUT: a second run reads them, another setting builds its own."""
    import radar2lidar.evaluation.density as density

    calls, scales = [], density.place_scales

    def recorded(signatures, poses, neighbours):
        calls.append((len(signatures), len(poses), neighbours))
        return scales(signatures, poses, neighbours)

    monkeypatch.setattr(density, "place_scales", recorded)

    def run(neighbours: int) -> str:
        res = _run([str(town["query"]), "--database", str(town["database"]), "--out",
                    str(tmp_path / "o"), "--no-refine", "--shortlist", "signature", "--candidates",
                    "5", "--set", f"evaluation.density_neighbours={neighbours}"])  # fmt: skip
        assert res.exit_code == 0, res.output
        return (tmp_path / "o" / "poses.csv").read_text()

    from radar2lidar.inference.embedder import load_embedder
    from radar2lidar.inference.pretrained import joint_run

    members = load_embedder(joint_run(None, log=lambda s: None)).members  # one scale each
    first = run(3)
    assert len(calls) == members and all(c[0] == c[1] > 5 and c[2] == 3 for c in calls)
    assert (tmp_path / "o" / "database_scales.npz").is_file()
    assert run(3) == first and len(calls) == members  # read from the cache, the same answers
    run(4)
    assert len(calls) == 2 * members and calls[-1][2] == 4


def test_joints_place_distance_adds_scan_contexts_term_as_the_evaluation_settings_say(town):
    """With evaluation.rerank_scan_context_weight = w, a scan's distance to each place of its
    shortlist is the embeddings' plus w times the Scan Context distance of its radar image to
    the place's lidar image, as `evaluate`'s re-rankings add it; the shortlist is the same."""
    from radar2lidar.baselines.scan_context import sc_distance_candidates
    from radar2lidar.inference.embedder import load_embedder
    from radar2lidar.inference.pretrained import joint_run
    from radar2lidar.pipelines import localize_database as dbs
    from radar2lidar.pipelines.localize import LocalizeOptions, PlaceSearch

    cfg = load_config("cpu")
    db = dbs.from_prepared(town["database"], None, None, cfg.representation, print, False)
    embedder = load_embedder(joint_run(None, log=lambda _: None))
    images = load_prepared(town["database"]).radar_sc[::7]
    opts = LocalizeOptions(candidates=5)

    def distances(weight: float) -> np.ndarray:
        ev = cfg.evaluation.model_copy(update={"rerank_scan_context_weight": weight})
        return PlaceSearch(db, opts, embedder, None, ev).distances(images)[0]

    plain, fused = distances(0.0), distances(0.5)
    listed = np.isfinite(plain)
    assert (listed == np.isfinite(fused)).all() and (listed.sum(axis=1) == 5).all()
    cand = np.nonzero(listed)[1].reshape(len(images), 5)
    term, _ = sc_distance_candidates(images, db.prepared.lidar_sc, cand)
    added = np.take_along_axis(fused - np.where(listed, plain, 0.0), cand, axis=1)
    assert term.min() > 0.05
    np.testing.assert_allclose(added, 0.5 * term, atol=1e-6)


def test_an_unknown_shortlist_names_the_choices(tmp_path: Path, town):
    res = _run([str(town["query"]), "--database", str(town["database"]), "--out",
                str(tmp_path / "o"), "--shortlist", "kd-tree"])  # fmt: skip
    assert res.exit_code == 2
    assert "coarse" in res.output and "signature" in res.output


@pytest.mark.slow
def test_the_python_localizer_gives_the_commands_poses_scan_by_scan(town, localized):
    """`Localizer`, one scan at a time with the query's odometry, answers as `localize` does
    over the whole drive: the same places, poses, scores and decisions, sequence filter and
    refinement included; `reset` starts a new drive."""
    from radar2lidar.datasets.factory import open_sequence
    from radar2lidar.localization.sequence import step_lengths
    from radar2lidar.pipelines.localize import LocalizeOptions
    from radar2lidar.pipelines.localizer import Localizer

    rows = _rows(localized / "poses.csv")
    seq = open_sequence(town["query"])
    loc = Localizer.open(
        town["database"], options=LocalizeOptions(sequence=3), cache=localized,
        mount=seq.radar_mount,
    )  # fmt: skip
    steps = step_lengths(seq.poses)
    poses = [loc.localize(seq.radar(i), step_m=float(steps[i])) for i in range(len(seq))]
    assert [p.place for p in poses] == [int(r["database_index"]) for r in rows]
    # a scan embedded alone rounds as in a batch to ~1e-6; refinement carries that to mm
    got = np.array([[p.x, p.y, p.yaw, p.score] for p in poses])
    want = np.array([[float(r[k]) for k in ("x", "y", "yaw", "score")] for r in rows])
    np.testing.assert_allclose(got[:, :2], want[:, :2], atol=0.02)
    np.testing.assert_allclose(got[:, 2:], want[:, 2:], atol=1e-3)
    assert [p.accepted for p in poses] == [r["accepted"] == "1" for r in rows]
    assert all(p.fitness is not None for p in poses)  # refined on the accumulated map
    loc.reset()  # a new drive: the first scan again answers as the first did
    assert loc.localize(seq.radar(0), step_m=0.0) == poses[0]


@pytest.mark.slow
def test_localize_refines_on_a_point_cloud_map(town):
    """A .pcd map (the drive's accumulated map as a point cloud: obstacle columns on sloping
    ground) refines as its occupancy map does."""
    pypcd4 = pytest.importorskip("pypcd4")
    from radar2lidar.datasets.occupancy_map import load_occupancy_map

    first = town["root"] / "loc_pcd_ref"
    args = [str(town["query"]), "--database", str(town["database"])]
    assert _run([*args, "--out", str(first)]).exit_code == 0
    occ = load_occupancy_map(first / "database_map" / "map.yaml")
    walls = occ.occupied_world_points()
    rng = np.random.default_rng(0)
    lo, hi = walls.min(axis=0) - 20, walls.max(axis=0) + 20
    ground = rng.uniform(lo, hi, (int(np.prod(hi - lo) / 4), 2))
    slope = lambda xy: 50.0 + 0.03 * xy[:, 0]  # noqa: E731
    cloud = np.concatenate(
        [np.column_stack([walls, slope(walls) + h]) for h in (0.8, 1.6, 2.4)]
        + [np.column_stack([ground, slope(ground)])]
    )
    pcd = town["root"] / "map.pcd"
    pypcd4.PointCloud.from_xyz_points(cloud.astype(np.float32)).save(pcd)
    out = town["root"] / "loc_pcd"
    res = _run([*args, "--map", str(pcd), "--out", str(out)])
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["map"] == str(pcd) and summary["refined"]
    refined = summary["stages"][-1]
    assert refined["stage"] == "metric refinement"
    assert refined["correct"]["position_error_m"]["median"] < 0.5


def test_a_rerun_recording_holds_the_map_route_and_every_scan(town, tmp_path: Path):
    """`--rerun`: the file is written and read back with the SDK: the map and route once,
    each scan's estimate, detections and images on the scan timeline."""
    pytest.importorskip("rerun")
    from rerun.chunk import RrdReader

    recording = tmp_path / "loc.rrd"
    res = _run(
        [str(town["query"]), "--database", str(town["database"]), "--out", str(tmp_path / "loc"),
         "--method", "scan-context", "--rerun", str(recording)]
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    rows: dict[str, int] = {}
    for chunk in RrdReader(recording).store().stream().to_chunks():
        entity = str(chunk.entity_path)
        rows[entity] = rows.get(entity, 0) + chunk.num_rows
    scans = json.loads((tmp_path / "loc" / "summary.json").read_text())["scans"]
    assert rows["/world/map"] == rows["/world/route"] == 1
    for entity in ("/world/estimate", "/world/detections", "/world/truth", "/images/radar",
                   "/images/lidar_of_chosen_place", "/score"):  # fmt: skip
        assert rows[entity] == scans, (entity, rows)
    assert not list(tmp_path.glob(".*partial"))


def test_a_recording_that_is_not_rrd_fails_before_any_work(town, tmp_path: Path):
    res = _run([str(town["query"]), "--database", str(town["database"]), "--out",
                str(tmp_path / "loc"), "--rerun", str(tmp_path / "loc.txt")])  # fmt: skip
    assert res.exit_code != 0 and "loc.txt" in res.output
    assert not list((tmp_path / "loc").glob("*"))  # nothing written (a lock at most)
