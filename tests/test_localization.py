"""Localisation stages on synthetic drives with known poses: yaw, metric refinement, sequence
filter, scan-to-scan odometry, detectors and the scores."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from preprocessing_util import SyntheticSequence

from radar2lidar.config import RepresentationConfig
from radar2lidar.datasets.base import RadarScan
from radar2lidar.evaluation.localization import accepted_pr, localization_metrics, pose_errors
from radar2lidar.evaluation.rerank import shift_to_yaw
from radar2lidar.geometry import compose, transform_points, wrap_angle
from radar2lidar.localization.detections import ca_cfar, detect, k_strongest
from radar2lidar.localization.matching import correlate, unit_spectra
from radar2lidar.localization.registration import cost, map_window, points_field, register
from radar2lidar.localization.sequence import SequenceFilter, reach, sequence_filter, step_lengths
from radar2lidar.pipelines.localize import registered_steps
from radar2lidar.preprocessing.lidar_map import accumulate_occupancy, save_occupancy_map
from radar2lidar.preprocessing.polar_images import radar_scan_context

CFG = RepresentationConfig()


@pytest.fixture(scope="module")
def drive(tmp_path_factory) -> SyntheticSequence:
    return SyntheticSequence(tmp_path_factory.mktemp("drive"), frames=24, walls=220)


@pytest.fixture(scope="module")
def occupancy(drive):
    return accumulate_occupancy(drive, CFG.height_band)


def _turned(scan: RadarScan, yaw: float) -> RadarScan:
    """The same sweep seen by a vehicle turned left by `yaw`: every bearing is `yaw` less."""
    return RadarScan(scan.power, scan.bearings - yaw, scan.range_resolution, scan.timestamp)


def test_yaw_comes_back_within_a_degree(drive):
    scan = drive.radar(5)
    db = radar_scan_context(scan, CFG)[None]
    rng = np.random.default_rng(0)
    turns = rng.uniform(-np.pi, np.pi, 12)
    queries = np.stack([radar_scan_context(_turned(scan, t), CFG) for t in turns])
    dist, shift = correlate(queries, unit_spectra(db), CFG.sectors, np.zeros((12, 1), np.int64))
    err = np.rad2deg(np.abs(wrap_angle(shift_to_yaw(shift[:, 0], CFG.sectors) - turns)))
    assert err.max() < 1.0, err  # sub-sector: the sectors are 3 degrees wide
    assert (dist < 0.3).all()  # the turned sweep re-binned is not quite the same image


def test_correlate_all_places_matches_candidate_form(drive):
    imgs = np.stack([radar_scan_context(drive.radar(i), CFG) for i in range(0, 24, 4)])
    spectra = unit_spectra(imgs)
    full_d, full_s = correlate(imgs[:3], spectra, CFG.sectors)
    cand = np.tile(np.arange(len(imgs)), (3, 1))
    d, s = correlate(imgs[:3], spectra, CFG.sectors, cand)
    np.testing.assert_allclose(full_d, d, atol=1e-9)
    np.testing.assert_allclose(full_s, s, atol=1e-9)
    assert np.argmin(full_d, axis=1).tolist() == [0, 1, 2]  # each scan finds itself


def test_detectors_find_the_walls(drive):
    scan = drive.radar(3)
    for hit in (k_strongest(scan.power, 12), ca_cfar(scan.power, k=12)):
        assert hit.any() and hit.sum(axis=1).max() <= 12
    pts = detect(scan, drive.radar_mount, "k-strongest", 12)
    assert pts.shape[1] == 2 and len(pts) > 100
    # detections land on the walls once placed at the true pose
    from scipy.spatial import cKDTree

    placed = transform_points(drive.poses[3], pts)
    assert np.median(cKDTree(drive.world_points[:, :2]).query(placed)[0]) < 0.5
    with pytest.raises(ValueError, match="unknown detector"):
        detect(scan, detector="nope")  # type: ignore[arg-type]


@pytest.mark.parametrize("detector", ["k-strongest", "cfar"])
def test_refinement_removes_a_3m_5deg_offset(drive, occupancy, detector):
    errors = []
    for i in (4, 12, 20):
        truth = drive.poses[i]
        pts = detect(drive.radar(i), drive.radar_mount, detector, 12)
        start = compose(truth, np.array([2.1, -2.1, np.deg2rad(5.0)]))  # 3 m and 5 degrees off
        field = map_window(occupancy, start[:2], 90.0)
        reg = register(field, pts, start)
        assert reg.cost < reg.initial_cost and reg.fitness > 0.8
        errors.append(pose_errors(reg.pose[None], truth[None]))
    pos, yaw = np.array([e[0][0] for e in errors]), np.array([e[1][0] for e in errors])
    assert pos.max() < 0.5 and yaw.max() < 1.0, (pos, yaw)


def test_refinement_never_makes_a_pose_worse(drive, occupancy):
    """From the true pose, 3 m off, or beyond the search, with real detections, only five of
    them, or noise: the refined pose never costs more than the start, by the cost itself. (A
    grid searched on every third of five points can lead away from the truth.)"""
    rng = np.random.default_rng(0)
    for i in (4, 12):
        truth = drive.poses[i]
        pts = detect(drive.radar(i), drive.radar_mount, "k-strongest", 12)
        sets = {"detections": pts, "five": pts[:5], "noise": rng.uniform(-40, 40, (300, 2))}
        for name, points in sets.items():
            for off in ([0.0, 0, 0], [2.1, -2.1, np.deg2rad(5)], [9.0, 7, np.deg2rad(40)]):
                start = compose(truth, np.array(off))
                field = map_window(occupancy, start[:2], 90.0)
                reg = register(field, points, start)
                before, after = cost(field, points, np.stack([start, reg.pose]))
                assert after <= before, (i, name, off, before, after)
                assert (reg.initial_cost, reg.cost) == pytest.approx((before, after))
    truth = drive.poses[8]
    field = map_window(occupancy, truth[:2], 90.0)
    reg = register(field, np.zeros((0, 2)), truth)  # nothing detected: the pose stays
    np.testing.assert_array_equal(reg.pose, truth)
    assert reg.fitness == 0.0
    far = truth + np.array([10_000.0, 0.0, 0.0])  # a place off the map: an empty window
    pts = detect(drive.radar(8), drive.radar_mount, "k-strongest", 12)
    reg = register(map_window(occupancy, far[:2], 90.0), pts, far)
    np.testing.assert_array_equal(reg.pose, far)
    assert reg.fitness == 0.0


def test_lidar_map_round_trip(tmp_path: Path, occupancy):
    from radar2lidar.datasets.occupancy_map import load_occupancy_map

    path = save_occupancy_map(tmp_path / "m", occupancy)
    back = load_occupancy_map(path)
    np.testing.assert_array_equal(back.occupied, occupancy.occupied)
    np.testing.assert_allclose(back.pixel_from_world, occupancy.pixel_from_world)
    assert 0 < occupancy.occupied.mean() < 0.2  # walls, not the ground the scans also hold


def test_scan_to_scan_odometry(drive):
    pts = [detect(drive.radar(i), drive.radar_mount, "k-strongest", 12) for i in range(6)]
    steps = registered_steps(pts)
    true = step_lengths(drive.poses[:6])
    np.testing.assert_allclose(steps[1:], true[1:], atol=0.3)
    assert points_field(pts[0]).metres.min() == 0.0


def _aliased_drive(seed: int, scans: int = 120, share_wrong: float = 0.45):
    """A straight database route (2 m apart) driven again at 2 m per scan; each scan's
    evidence points at its true place, except `share_wrong` of scans, which favour a random
    distant place (a repeated-looking place elsewhere)."""
    rng = np.random.default_rng(seed)
    places = np.column_stack([np.arange(400) * 2.0, np.zeros(400), np.zeros(400)])
    truth = 60 + np.arange(scans)
    dist = rng.uniform(0.5, 1.0, (scans, 400))
    dist[np.arange(scans), truth] = 0.3
    wrong = rng.random(scans) < share_wrong
    dist[np.flatnonzero(wrong), rng.integers(0, 400, wrong.sum())] = 0.1
    return dist, places, truth, np.full(scans, 2.0)


def test_sequence_filter_beats_single_scans():
    dist, places, truth, steps = _aliased_drive(0)
    single = np.argmin(dist, axis=1)
    fused, prob = sequence_filter(dist, steps, places, window=5)
    single_recall = np.mean(np.abs(single - truth) <= 1)
    fused_recall = np.mean(np.abs(fused - truth) <= 1)
    assert single_recall < 0.65 and fused_recall > 0.9, (single_recall, fused_recall)
    assert ((prob > 0) & (prob <= 1)).all()
    # a window of one is the single-scan choice
    np.testing.assert_array_equal(sequence_filter(dist, steps, places, window=1)[0], single)


def test_a_step_moves_belief_only_within_its_reach_and_grows_the_graph_once():
    """The stateful filter's graph is built once and rebuilt only for a step beyond it; each
    transition is a distribution over the spots within that step's reach."""
    places = np.column_stack([np.arange(200) * 1.0, np.zeros(200), np.zeros(200)])
    filt = SequenceFilter(places)
    move = filt.transition(2.0)
    graph = filt.graph
    np.testing.assert_allclose(np.asarray(move.sum(axis=0)).ravel(), 1.0)
    dst, src = move.nonzero()
    assert np.abs(dst - src).max() == int(reach(2.0))  # 1 m apart: spots up to 8 m on
    filt.transition(2.5)
    assert filt.graph is graph  # within the room built for the first step
    filt.transition(20.0)
    assert filt.graph is not graph and filt.graph.reach_m >= reach(20.0)


def test_localization_metrics_and_pr():
    truth = np.zeros((4, 3))
    est = np.array([[1.0, 0, 0.01], [4.0, 0, 0], [0, 12.0, 0], [0.5, 0, -0.02]])
    m = localization_metrics(est, truth, (3.0, 5.0, 10.0), correct_m=3.0)
    assert m["recall"] == {"3": 0.5, "5": 0.75, "10": 0.75}
    assert m["correct"]["position_error_m"]["median"] == pytest.approx(0.75)
    assert m["correct"]["yaw_error_deg"]["median"] == pytest.approx(np.rad2deg(0.015))
    pos = pose_errors(est, truth)[0]
    pr = accepted_pr(np.array([0.9, 0.2, 0.1, 0.8]), pos, 3.0)
    assert pr.precision[0] == 1.0 and pr.recall.max() == 0.5  # the two good ones score highest
