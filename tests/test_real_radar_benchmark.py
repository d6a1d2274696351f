"""`benchmark real` end to end on a synthetic stand-in: a simulated Oxford-layout drive whose GPS
track is written from the simulator's own drive under a known transform, in a hand-made map."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from map_world_util import hand_made_world
from typer.testing import CliRunner

from radar2lidar.cli.main import app
from radar2lidar.config import load_config
from radar2lidar.datasets.conventions import NAVTECH_SWEEP_US
from radar2lidar.geometry import interpolate_poses, inverse, transform_points
from radar2lidar.preprocessing.store import load_prepared
from radar2lidar.simulation.api import simulate
from radar2lidar.simulation.jobs import map_jobs

UTM_FROM_MAP = np.array([5_736_000.0, -619_900.0, 0.8])  # (north, -east) of map points
FAST = [
    "training.epochs=1",
    "training.triplets_per_epoch=32",
    "training.bn_recalibration_batches=1",
    "simulation.lidar_columns=360",
]


@pytest.mark.slow
def test_benchmark_real_places_every_query_where_the_simulator_put_it(tmp_path: Path):
    map_yaml, route = hand_made_world(tmp_path)
    cfg = load_config(
        "cpu",
        None,
        [*FAST, "simulation.layout=oxford", "simulation.world=map", "simulation.max_frames=40"],
    )
    (drive_dir,) = simulate(
        cfg.simulation, tmp_path / "drive", map_yaml=map_yaml, pose_files=[route], progress=False
    )
    drive = map_jobs(cfg.simulation, map_yaml, [route])[0][0].drive  # the simulated motion
    utm = transform_points(inverse(UTM_FROM_MAP), drive.poses[:, :2])
    rows = [
        f"{t},7,0,0,0,0,0,0,{n:.3f},{-w:.3f},0,30U"
        for t, (n, w) in zip(drive.times_us, utm, strict=True)
    ]
    head = "timestamp,num_satellites,latitude,longitude,altitude,latitude_sigma,"
    head += "longitude_sigma,altitude_sigma,northing,easting,down,utm_zone"
    (drive_dir / "gps" / "gps.csv").write_text("\n".join([head, *rows]) + "\n")

    out = tmp_path / "bench"
    args = ["benchmark", "real", "--queries", str(drive_dir), "--map", str(map_yaml)]
    args += ["--route", str(route), "--train-route", str(route.with_name("route_b.txt"))]
    args += ["--out", str(out), "--stride", "1", "--train-joint"]  # default: the shipped model
    args += ["--distractors", "0,30", "--distractor-source", "town:7001"]  # the scale study
    for o in [*FAST, "simulation.route_length=150"]:
        args += ["--set", o]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "exhaustive" in r.output and "R@1" in r.output  # the table (wrapped at 80 columns)
    res = json.loads((out / "real_radar.json").read_text())

    # ground truth: where the simulator had the radar at mid-sweep, within 0.5 m
    truth = np.loadtxt(drive_dir / "ground_truth_radar_poses.txt")
    at_mid = interpolate_poses(drive.times_us, drive.poses, truth[:, 0] + NAVTECH_SWEEP_US // 2)
    placed = np.array(res["query_poses"])
    assert len(placed) == len(truth) == 40
    assert np.linalg.norm(placed[:, :2] - at_mid[:, :2], axis=1).max() < 0.5
    assert res["alignment"]["median_residual_m"] < 0.5

    assert set(res["methods"]) >= {"Scan Context (exhaustive)", "Joint", "DiSCO"}
    assert res["cross_modal_realism"]["real"]["scans"] == 40  # the measure, every run
    assert (out / res["cross_modal_realism"]["figure"]).is_file()
    db_path = out / "prepared" / "session_00_map_frame.npz"  # the database, as searched
    db_xy = load_prepared(db_path).poses[:, :2]
    assert res["database"]["frames"] == len(db_xy)
    metres = np.linalg.norm(placed[:, None, :2] - db_xy[None], axis=2)  # [Q, M]
    for name, m in res["methods"].items():
        # the ranking is the whole database, so recall@n ends at the share of queries with a
        # frame within 10 m (all of them here): a ranking that repeats or loses frames cannot
        assert m["ranking_length"] == len(db_xy), name
        assert m["recall@n"][-1] == pytest.approx(np.mean(metres.min(axis=1) <= 10)) == 1.0
        top1 = metres[np.arange(len(placed)), res["top1"][name]]  # recomputed from the top-1s
        for d, got in m["recall@1_by_distance"].items():
            assert got == pytest.approx(np.mean(top1 <= float(d))), (name, d)
    assert all((out / f).stat().st_size > 5_000 for f in res["figures"])
    trained = ["joint", "disco-radar", "disco-lidar"]
    assert res["trained"]["methods"] == trained
    assert "train joint, disco-radar, disco-lidar (2 processes)" in res["timings_s"]
    assert [Path(p).name for p in res["trained"]["on"]] == ["route_first45.txt", "route_b.txt"]

    # the scale study: both query sets at each count, with every method
    scale = json.loads((out / "scale.json").read_text())
    assert scale["sources"] == ["town_7001"] and (out / scale["figure"]).stat().st_size > 5_000
    assert set(scale["simulated"]) == set(scale["real"]) == {"0", "30"}
    alone, grown = scale["real"]["0"], scale["real"]["30"]
    assert set(alone) == set(res["methods"]) and "Joint + exhaustive re-rank" in alone
    for name, m in res["methods"].items():  # no wrong places: the table's own figures
        assert alone[name]["recall@1_by_distance"] == m["recall@1_by_distance"], name
    for name in ("Scan Context (exhaustive)", "Joint"):  # a place can only lose ranks
        for stat in ("median_rank", "worst_rank"):
            assert grown[name][stat] >= alone[name][stat], (name, stat)
    assert all(m["ms_per_query"] > 0 and m["database_mb"] > 0 for m in grown.values())
    assert grown["Joint"]["database_mb"] > alone["Joint"]["database_mb"]
    assert len(scale["simulated"]["0"]["Joint"]["recall@1_by_distance"]) == 3
    assert "wrong places" in (out / "results.md").read_text()
    # the transfer measure: here the "real" scans are simulated too, so each lies nearer its
    # twin than any wrong place (transfer_measure's values: tests/test_evaluation_transfer.py)
    for transfer, places in ((res["transfer"], len(db_xy)), (scale["transfer"]["30"], 75)):
        for kind in ("signature", "embedding"):
            to_twin = np.array(transfer[f"{kind}_to_twin"])
            wrong = np.array(transfer[f"{kind}_to_nearest_wrong_place"])
            assert len(to_twin) == 40 and np.median(to_twin) < np.median(wrong), kind
            ranks = np.array(transfer[f"{kind}_real_rank_of_twin_top1"])
            assert ranks.min() >= 1 and ranks.max() <= places, kind

    # a re-run reuses the database and the models; its scale study builds every place from
    # the worlds' geometry
    weights = sorted((out / "runs").glob("*/checkpoints/*/model.safetensors"))
    stamps = [w.stat().st_mtime_ns for w in weights]
    again = CliRunner().invoke(app, [*args, "--distractor-render", "geometry"])
    assert again.exit_code == 0, again.output
    geometry = json.loads((out / "scale.json").read_text())
    assert (scale["render"], geometry["render"]) == ("simulated", "geometry")
    assert (out / "distractors" / "town_7001_geometry.npz").is_file()
    assert set(geometry["real"]) == {"0", "30"} and set(geometry["real"]["30"]) == set(grown)
    timings = json.loads((out / "real_radar.json").read_text())["timings_s"]
    assert timings[f"simulate {out.name}"] < 1.0
    assert {k for k in timings if k.startswith("train")} == {f"train {m}" for m in trained}
    assert len(weights) == 3 and [w.stat().st_mtime_ns for w in weights] == stamps


def test_a_gps_track_that_misses_the_scans_is_a_clear_error(tmp_path: Path):
    from datasets_util import write_oxford

    from radar2lidar.config import RepresentationConfig
    from radar2lidar.errors import DatasetError
    from radar2lidar.pipelines.real_radar import real_queries

    _, route = hand_made_world(tmp_path)
    stamps = write_oxford(tmp_path / "drive", n=3)
    xy = np.loadtxt(route)[:, :2]
    gps = tmp_path / "gps.csv"
    t0 = int(stamps[0]) - 10**9  # the track ends long before the first scan
    rows = [f"{t0 + k * 200_000},{x:.3f},{-y:.3f}" for k, (x, y) in enumerate(xy)]
    gps.write_text("timestamp,northing,easting\n" + "\n".join(rows) + "\n")
    with pytest.raises(DatasetError, match="does not cover the radar scans") as e:
        real_queries(tmp_path / "drive", gps, xy, RepresentationConfig())
    assert e.value.path == gps
    gps.write_text("timestamp,northing,easting\n1,5,5\n2,5,5\n3,5,5\n")  # standing still
    with pytest.raises(DatasetError, match="cannot be aligned"):
        real_queries(tmp_path / "drive", gps, xy, RepresentationConfig())
    gps.write_text("timestamp,northing\n1,2\n")
    with pytest.raises(DatasetError, match="missing column"):
        real_queries(tmp_path / "drive", gps, xy, RepresentationConfig())


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--distractors", "1000000", "--distractor-source", "town:7001"], "give only"),
        (["--distractors", "10", "--distractor-source", "nowhere/poses.txt"], "not found"),
        (["--distractors", "10", "--distractor-source", "town:seven"], "seed is an integer"),
        (["--distractors", "ten"], "comma-separated whole numbers"),
    ],
)
def test_bad_distractor_requests_are_one_line_errors(tmp_path: Path, extra, message):
    """A source that does not exist, or more wrong places than the sources hold: exit code 2,
    one line naming it, before any work (nothing is simulated)."""
    map_yaml, route = hand_made_world(tmp_path)
    out = tmp_path / "bench"
    args = ["benchmark", "real", "--queries", str(tmp_path), "--map", str(map_yaml)]
    r = CliRunner().invoke(app, [*args, "--route", str(route), "--out", str(out), *extra])
    assert r.exit_code == 2, r.output
    assert message in " ".join(r.output.split()) and "Traceback" not in r.output
    assert not (out / "simulation").exists() and not (out / "distractors").exists()
