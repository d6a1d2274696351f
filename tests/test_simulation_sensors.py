"""Sensor models on hand-built worlds: geometry both sensors share, and how they differ."""

from __future__ import annotations

import numpy as np
import pytest

from radar2lidar.config import SimulationConfig
from radar2lidar.simulation.lidar import LIDAR_PRESETS, simulate_lidar
from radar2lidar.simulation.radar import RadarSimulator
from radar2lidar.simulation.radar_model import OXFORD_RADAR_MODEL, RANDOMISED_RANGES, calibrated
from radar2lidar.simulation.raycast import cast
from radar2lidar.simulation.world import Material, WorldBuilder, rectangle

RES = OXFORD_RADAR_MODEL.range_resolution


def wall_world(x: float = 20.0, material: Material = Material.BUILDING, height: float = 8.0):
    wb = WorldBuilder()
    wb.polygon(rectangle(x + 1.0, 0.0, 2.0, 30.0), 0.0, height, material)
    return wb


def test_cast_ranges_incidence_and_order():
    wb = WorldBuilder()
    wb.polygon(rectangle(20.0, 0.0, 2.0, 10.0), 0.0, 5.0, Material.BUILDING)
    h = cast(wb.build(), (0.0, 0.0), 0.0, 360, 100.0)
    assert h.range[0, 0] == pytest.approx(19.0, abs=1e-4)  # front face
    assert h.range[0, 1] == pytest.approx(21.0, abs=1e-4)  # back face, sorted behind
    assert h.cos_incidence[0, 0] == pytest.approx(1.0, abs=1e-6)
    assert h.range[10, 0] == pytest.approx(19.0 / np.cos(np.deg2rad(10)), rel=1e-4)
    assert not h.valid[180].any()  # nothing behind the sensor


def test_cast_keeps_nearest_when_full():
    rng = np.random.default_rng(0)
    wb = WorldBuilder()
    for xy in rng.uniform(-50, 50, (300, 2)):
        wb.polygon(rectangle(*xy, 1.0, 1.0), 0.0, 5.0, Material.POLE)
    w = wb.build()
    few = cast(w, (0.3, 0.2), 0.0, 360, 100.0, max_hits=4)
    many = cast(w, (0.3, 0.2), 0.0, 360, 100.0, max_hits=64)
    np.testing.assert_allclose(few.range, many.range[:, :4])


def test_thin_segment_credited_only_when_asked():
    wb = WorldBuilder()
    wb.polygon(
        rectangle(50.0, 0.05, 0.02, 0.02), 0.0, 5.0, Material.POLE
    )  # narrower than a ray gap
    w = wb.build()
    assert not cast(w, (0.0, 0.0), 0.0, 100, 100.0).valid.any()
    thin = cast(w, (0.0, 0.0), 0.0, 100, 100.0, thin=True)
    assert thin.valid.any() and (thin.cover[thin.valid] < 1).all()


def test_lidar_wall_range_height_and_ground():
    pts = simulate_lidar(
        wall_world().build(), (0.0, 0.0), 0.0, 1.8, LIDAR_PRESETS["hdl32"], np.random.default_rng(0)
    )
    ahead = pts[(np.abs(np.arctan2(pts[:, 1], pts[:, 0])) < np.deg2rad(2)) & (pts[:, 2] > -1.0)]
    assert np.median(ahead[:, 0]) == pytest.approx(20.0, abs=0.1)
    assert ahead[:, 2].max() <= 8.0 - 1.8 + 0.1  # nothing above the roof
    ground = pts[pts[:, 2] < -1.7]
    assert len(ground) > 1000 and np.abs(ground[:, 2] + 1.8).max() < 0.1
    sector = np.abs(np.arctan2(pts[:, 1], pts[:, 0])) < np.arctan(14 / 21)
    assert (pts[sector, 0] < 20.3).all()  # nothing seen through the wall


def radar_scan(world, seed=0, radar_model="original", **pose):
    sim = RadarSimulator(calibrated(OXFORD_RADAR_MODEL, radar_model), seed)
    return sim.sweep(world, pose.get("xy", (0.0, 0.0)), pose.get("yaw", 0.0), 2.0)


def test_radar_clockwise_azimuths_and_wall_range():
    wb = WorldBuilder()
    wb.polygon(rectangle(0.0, -30.0, 40.0, 2.0), 0.0, 8.0, Material.BUILDING)  # to the right
    scan = radar_scan(wb.build())
    assert scan.dtype == np.uint8 and scan.shape == (400, OXFORD_RADAR_MODEL.bins)
    # clockwise: the right-hand side (bearing -90 deg) is azimuth 100 of 400
    peak_row = scan[:, int(25 / RES) :].max(axis=1)
    assert abs(int(np.argmax(peak_row)) - 100) <= 2
    assert np.argmax(scan[100]) * RES == pytest.approx(29.0, abs=0.3)


def test_radar_sees_behind_vegetation_lidar_does_not():
    wb = wall_world(40.0)
    wb.polygon(rectangle(20.0, 0.0, 1.5, 30.0), 0.0, 4.0, Material.VEGETATION)  # a tall hedge
    w = wb.build()
    pts = simulate_lidar(w, (0.0, 0.0), 0.0, 1.8, LIDAR_PRESETS["hdl32"], np.random.default_rng(0))
    below_top = pts[(np.abs(pts[:, 1]) < 2) & (pts[:, 2] < 4.0 - 1.8 - 0.2)]
    assert (below_top[:, 0] < 21).all()  # lidar stops at the hedge (it sees over it only)
    scan = radar_scan(w)
    behind = scan[[398, 399, 0, 1, 2], int(39.5 / RES) : int(40.5 / RES)].max()
    assert behind > 60  # the building behind the hedge is still a strong radar echo
    assert behind > scan[[398, 399, 0, 1, 2], int(30 / RES) : int(38 / RES)].max() + 20


def test_radar_needs_radar_physics_not_just_geometry():
    """Radar and lidar differ: speckle, a noise floor, sparse quantised codes."""
    scan = radar_scan(wall_world().build())
    empty = scan[200:, int(100 / RES) :]  # behind the sensor: nothing there
    assert np.median(empty) < 15 and empty.max() > 0  # a noise floor, not zeros
    codes = set(np.unique(scan[:, :200]).tolist())
    # integer amplitudes in dB, like the real sensor: 0, 6, 9, 12, 14, 15, 17 but never 1-5, 7 ...
    assert {0, 6, 9, 12, 14, 15, 17}.issubset(codes)
    assert not ({1, 2, 3, 4, 5, 7, 8, 10, 11, 13, 16} & codes)


def test_range_skirt_lifts_the_far_bins_of_azimuths_with_echoes():
    """The calibrated model's skirt: an azimuth that sees a wall at 45 m is brighter over its
    whole far range than an empty one; the original model's far field is noise everywhere."""
    wb = WorldBuilder()
    wb.polygon(rectangle(0.0, -46.0, 30.0, 2.0), 0.0, 8.0, Material.BUILDING)  # to the right
    far = slice(int(60 / RES), int(80 / RES))
    lift = {}
    for model in ("original", "calibrated"):
        scan = radar_scan(wb.build(), radar_model=model)
        wall = np.median(scan[95:106, far])  # bearing -90 deg is azimuth 100
        empty = np.median(scan[250:350, far])  # nothing there
        lift[model] = float(wall - empty)
    assert lift["original"] <= 1.0, lift
    assert lift["calibrated"] >= 6.0, lift


def test_stress_radar_lies_beyond_every_randomised_range_and_blurs_a_wall():
    """No training meets it: each randomised parameter is past its range's upper end (the gain
    at its middle, the streak chance at its cap), and a post's echo spreads over more azimuths
    than the calibrated model's."""
    stress = calibrated(OXFORD_RADAR_MODEL, "stress")
    for name, (lo, hi) in RANDOMISED_RANGES.items():
        value = getattr(stress, name)
        if name == "gain_db":
            assert value == (lo + hi) / 2
        else:
            assert value > hi or (name == "streak_probability" and value == 1.0), name
    assert SimulationConfig(radar_model="stress").radar_model == "stress"
    wb = WorldBuilder()
    wb.polygon(rectangle(-0.5, -30.5, 1.0, 1.0), 0.0, 4.0, Material.BUILDING)  # 30 m right
    lit = {}
    for model in ("calibrated", "stress"):
        post = radar_scan(wb.build(), radar_model=model)[:, int(29 / RES) : int(31 / RES)]
        lit[model] = int((post.max(axis=1) > 60).sum())  # azimuths that see the post strongly
    assert lit["stress"] > lit["calibrated"], lit


def test_unknown_radar_model_names_the_choices():
    with pytest.raises(ValueError, match="calibrated"):
        calibrated(OXFORD_RADAR_MODEL, "lidar-like")


def test_weather_degrades_lidar_only():
    w = wall_world(60.0).build()
    model = LIDAR_PRESETS["hdl32"]
    clear = simulate_lidar(w, (0.0, 0.0), 0.0, 1.8, model, np.random.default_rng(0))
    fog = simulate_lidar(w, (0.0, 0.0), 0.0, 1.8, model, np.random.default_rng(0), "fog")
    far = lambda p: (np.hypot(p[:, 0], p[:, 1]) > 40).sum()  # noqa: E731
    near = lambda p: (np.hypot(p[:, 0], p[:, 1]) < 3).sum()  # noqa: E731
    assert far(fog) < 0.3 * far(clear)
    assert near(fog) > near(clear) + 100  # droplet echoes


def test_radar_randomisation_draws_inside_its_ranges_and_keeps_defaults_inside():
    from dataclasses import asdict

    from radar2lidar.simulation.radar_model import RANDOMISED_RANGES, RadarModel, randomised

    base = calibrated(RadarModel(), "calibrated")
    for key, (lo, hi) in RANDOMISED_RANGES.items():
        assert lo <= asdict(base)[key] <= hi, key  # the default radar is one of the draws' radars
    draws = [randomised(base, np.random.default_rng([s, 5150])) for s in range(50)]
    for key, (lo, hi) in RANDOMISED_RANGES.items():
        values = np.array([getattr(d, key) for d in draws])
        assert (values >= lo).all() and (values <= hi).all()
        assert values.std() > 0.15 * (hi - lo)  # spread across the range, not one value
    assert randomised(base, np.random.default_rng([3, 5150])) == draws[3]  # seeded
    untouched = set(asdict(base)) - set(RANDOMISED_RANGES)
    assert all(getattr(draws[0], k) == getattr(base, k) for k in untouched)
