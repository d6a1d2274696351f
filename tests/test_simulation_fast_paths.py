"""The simulator's fast paths against their references: the segment grid against the exhaustive
cast, the compiled first-surface search and radar visibility against numpy, the radar's facet
table against facets computed per hit, actors built at once against actors built one by one, and
a session whose lidar runs in a second process against the same session in one."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import radar2lidar.simulation.world as world_module
from radar2lidar.config import load_config
from radar2lidar.simulation.api import simulate
from radar2lidar.simulation.gaussian import gaussian_filter1d
from radar2lidar.simulation.jobs import town_jobs
from radar2lidar.simulation.lidar import LIDAR_PRESETS, _first_surfaces, first_surfaces_reference
from radar2lidar.simulation.radar import (
    RadarSimulator,
    _visibility,
    facet_brightness,
    visibility_reference,
)
from radar2lidar.simulation.radar_model import RadarModel
from radar2lidar.simulation.raycast import cast
from radar2lidar.simulation.segment_grid import SegmentGrid
from radar2lidar.simulation.world import Material, World, WorldBuilder, circle, rectangle
from tests.map_world_util import hand_made_world

HIT_FIELDS = ("range", "segment", "cos_incidence", "cover")


def city(n_blocks: int = 3000, seed: int = 0) -> World:
    """Boxes on a 4 m lattice over 400 m (shared corners and collinear faces give equal ranges,
    where the order segments are met in decides), plus short random segments (thin poles)."""
    rng = np.random.default_rng(seed)
    b = WorldBuilder()
    cells = rng.choice(100 * 100, n_blocks, replace=False)
    for c in cells:
        x, y = (c % 100) * 4.0 - 200, (c // 100) * 4.0 - 200
        b.polygon(rectangle(x, y, 4.0, 4.0), 0.0, float(rng.uniform(1, 20)), Material.BUILDING)
    for _ in range(500):
        p = rng.uniform(-200, 200, 2)
        b.polygon(np.array([p, p + rng.normal(0, 0.05, 2)]), 0.0, 3.0, Material.POLE)
    return b.build()


def brute_near(w: World, xy: np.ndarray, radius: float) -> np.ndarray:
    """Ids of the segments whose nearest point lies within `radius` of `xy`."""
    d = w.b - w.a
    t = np.clip(np.einsum("ij,ij->i", xy - w.a, d) / np.maximum((d * d).sum(1), 1e-12), 0, 1)
    return np.flatnonzero(np.hypot(*(w.a + t[:, None] * d - xy).T) <= radius)


@pytest.fixture(scope="module")
def indexed_city():
    w = city()
    assert len(w) < world_module.INDEX_MIN_SEGMENTS  # small enough to be cheap to test...
    w._grid = SegmentGrid.build(w.a, w.b, cell=16.0)  # ...so index it by hand
    return w


def test_grid_lists_every_segment_within_range(indexed_city):
    rng = np.random.default_rng(1)
    for xy in rng.uniform(-260, 260, (40, 2)):
        for radius in (5.0, 40.0, 165.0):
            near = indexed_city.near(tuple(xy), radius)
            assert np.all(np.diff(near) > 0)  # ascending, no repeats
            assert np.isin(brute_near(indexed_city, xy, radius), near).all()
    assert len(indexed_city.near((0.0, 0.0), 40.0)) < len(indexed_city) / 4  # it does prune


@pytest.mark.parametrize("thin", [False, True])
def test_indexed_cast_is_the_exhaustive_cast(indexed_city, thin):
    rng = np.random.default_rng(2)
    for x, y, yaw in np.column_stack([rng.uniform(-210, 210, (12, 2)), rng.uniform(-3, 3, 12)]):
        for n_rays, max_range, max_hits in ((720, 100.0, 16), (1200, 165.0, 32), (360, 30.0, 4)):
            fast = cast(indexed_city, (x, y), yaw, n_rays, max_range, max_hits, thin)
            ref = cast(indexed_city, (x, y), yaw, n_rays, max_range, max_hits, thin, indexed=False)
            for f in HIT_FIELDS:
                np.testing.assert_array_equal(getattr(fast, f), getattr(ref, f), err_msg=f)
            assert fast.valid.any()


def test_a_scene_keeps_its_static_worlds_grid_and_casts_its_actors(indexed_city):
    car = WorldBuilder()
    car.polygon(rectangle(3.0, 0.0, 4.5, 1.8), 0.0, 1.5, Material.CAR)
    scene = World.concat([indexed_city, car.build()])
    assert scene.grid() is indexed_city.grid()
    near = scene.near((0.0, 0.0), 50.0)
    assert set(range(len(indexed_city), len(scene))) <= set(near.tolist())
    hits = cast(scene, (0.0, 0.0), 0.0, 720, 50.0)
    exhaustive = cast(scene, (0.0, 0.0), 0.0, 720, 50.0, indexed=False)
    np.testing.assert_array_equal(hits.range, exhaustive.range)
    assert hits.segment[0, 0] >= len(indexed_city)  # the car, dead ahead, is the first surface


def test_small_worlds_are_cast_exhaustively():
    assert city(50).near((0.0, 0.0), 100.0) is None


def test_compiled_first_surfaces_match_numpy(indexed_city):
    w = indexed_city
    tan_e = np.tan(np.deg2rad(np.asarray(LIDAR_PRESETS["hdl32"].elevations_deg)))
    rng = np.random.default_rng(3)
    for x, y in rng.uniform(-220, 220, (6, 2)):
        hits = cast(w, (x, y), 0.4, 900, 100.0, max_hits=16)
        fast = _first_surfaces(hits.range, hits.segment, hits.cos_incidence, w.z0, w.z1, tan_e, 1.8)
        ref = first_surfaces_reference(
            hits.range, hits.segment, hits.cos_incidence, w.z0, w.z1, tan_e, 1.8
        )
        for a, b in zip(fast, ref, strict=True):
            assert a.dtype == b.dtype
            np.testing.assert_array_equal(a, b)
        assert np.isinf(fast[0]).any() and np.isfinite(fast[0]).any()  # misses and hits both


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def test_lidar_in_a_second_process_writes_the_same_session(tmp_path, monkeypatch):
    import radar2lidar.simulation.session_run as session_run

    # a short drive, split all the same
    monkeypatch.setattr(session_run, "LIDAR_APART_MIN_FRAMES", 0)
    pools: list[int] = []
    spawn = session_run.spawn_pool
    monkeypatch.setattr(session_run, "spawn_pool", lambda n: pools.append(n) or spawn(n))
    map_yaml, route = hand_made_world(tmp_path)
    cfg = load_config("cpu", overrides=["simulation.world=map"]).simulation
    kwargs = {"map_yaml": map_yaml, "pose_files": [route], "progress": False}
    one = simulate(cfg, tmp_path / "one", workers=1, **kwargs)[0]
    assert pools == []
    two = simulate(cfg, tmp_path / "two", workers=2, **kwargs)[0]  # 2 cores, 1 session: apart
    assert pools == [1]  # the lidar's process
    assert len(list((one / "sensor_data" / "Ouster").iterdir())) > 10
    assert _files(one) == _files(two)


def test_compiled_visibility_matches_numpy(indexed_city):
    sim = RadarSimulator(RadarModel(), seed=0)
    for xy in ((0.0, 0.0), (37.0, -52.0)):
        hits = cast(indexed_city, xy, 0.3, 2000, 120.0, max_hits=32, thin=True)
        args = (
            hits.valid, np.maximum(hits.segment, 0), hits.range, hits.cover,
            indexed_city.material, indexed_city.z0, indexed_city.z1,
            sim._opacity, sim._is_volume, 1.8, np.tan(np.deg2rad(-6.0)), np.tan(np.deg2rad(4.0)),
        )  # fmt: skip
        compiled, reference = _visibility(*args), visibility_reference(*args)
        assert (compiled[1] > 0).sum() > 1000  # many surfaces seen
        for c, r in zip(compiled, reference, strict=True):
            np.testing.assert_array_equal(c, r)


def test_facets_of_a_scene_match_facets_computed_per_hit(indexed_city):
    moving = WorldBuilder()
    moving.polygon(rectangle(3.0, 4.0, 4.5, 1.8, 0.4), 0.2, 1.6, Material.CAR)
    scene = World.concat([indexed_city, moving.build()])
    assert scene.base is indexed_city
    sim = RadarSimulator(RadarModel(), seed=0)
    hit = np.array([0, 5, len(indexed_city) + 2, 17, len(indexed_city)])
    expected = facet_brightness(scene.a[hit], scene.b[hit], sim.m.facet_sigma_db)
    np.testing.assert_array_equal(sim._facets(scene, hit), expected)  # the table is made
    np.testing.assert_array_equal(sim._facets(scene, hit), expected)  # and reused


def test_actors_built_at_once_match_actors_built_one_by_one():
    cfg = load_config("cpu", None, ["simulation.route_length=300"], environ={}).simulation
    actors = town_jobs(cfg)[0][0].actors
    assert actors.is_car.any() and (~actors.is_car).any()
    for t in (0.0, 7.3):
        one_by_one = WorldBuilder()
        s = (actors.offset + actors.speed * t) % actors.length
        pos = actors.start + actors.direction * s[:, None]
        for car in (True, False):  # the order world_at promises: cars, then people
            for i in np.nonzero(actors.is_car == car)[0]:
                p, d, size, h = pos[i], actors.direction[i], actors.size[i], actors.height[i]
                if car:
                    corners = rectangle(*p, size[0], size[1], np.arctan2(d[1], d[0]))
                    one_by_one.polygon(corners, 0.2, h, Material.CAR)
                else:
                    one_by_one.polygon(circle(*p, size[1] / 2, 5), 0.0, h, Material.PERSON)
        batched, reference = actors.world_at(t), one_by_one.build()
        for name in ("a", "b", "z0", "z1", "material", "obj"):
            np.testing.assert_array_equal(getattr(batched, name), getattr(reference, name))


@pytest.mark.parametrize("mode", ["reflect", "nearest", "wrap"])
def test_gaussian_smoothing_equals_scipy_to_the_bit(mode):
    """Short lines (shorter than the kernel), long ones, both axes, the simulator's sigmas."""
    from scipy.ndimage import gaussian_filter1d as scipy_gaussian

    rng = np.random.default_rng(3)
    for n, sigma in [(1, 2.0), (5, 4.0), (17, 37.5), (400, 4.0), (1000, 60 / 0.8), (3360, 2.0)]:
        for shape, axis in [((n,), -1), ((n, 2), 0), ((3, n), 1)]:
            x = rng.normal(0.0, 50.0, shape)
            want = scipy_gaussian(x, sigma, axis=axis, mode=mode)
            assert np.array_equal(gaussian_filter1d(x, sigma, axis=axis, mode=mode), want)


def test_the_simulate_main_process_imports_no_kernels():
    """numba and scipy take about a second to import; the process that only builds the jobs
    and spreads them over workers imports neither."""
    code = (
        "import sys, radar2lidar.simulation.api\n"
        "print(sorted({'numba', 'scipy', 'torch'} & set(sys.modules)))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"
