"""Wrong places built straight from a world's geometry (issue 22's 100,000-place database): the
survey map of a world, and the places of a town source, cached and nested like simulated ones."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from map_world_util import hand_made_world

from radar2lidar.config import load_config
from radar2lidar.pipelines.distractors import FAR_AWAY_M, DistractorSource, distractor_pool
from radar2lidar.pipelines.geometry_places import build_from_geometry
from radar2lidar.pipelines.stages import StageTimer
from radar2lidar.preprocessing.store import load_prepared
from radar2lidar.simulation.map_world import world_occupancy
from radar2lidar.simulation.world import Material, WorldBuilder, rectangle

SMALL = ["simulation.route_length=150", "simulation.max_frames=12"]


def test_the_survey_map_holds_every_cell_a_surface_crosses_and_no_people():
    wb = WorldBuilder()
    wb.polygon(rectangle(0.0, 0.0, 10.0, 4.0), 0.0, 8.0, Material.BUILDING)
    wb.polygon(rectangle(20.0, 0.0, 0.5, 0.5), 0.0, 1.8, Material.PERSON)
    occ = world_occupancy(wb.build(), resolution=0.25)

    t = np.linspace(0.0, 1.0, 4001)[:, None]
    corners = rectangle(0.0, 0.0, 10.0, 4.0)
    edges = [a + t * (b - a) for a, b in zip(corners, np.roll(corners, -1, axis=0), strict=True)]
    on_outline = occ.world_to_pixel(np.concatenate(edges))
    assert occ.occupied[on_outline[:, 1], on_outline[:, 0]].all()
    # the outline only: 28 m of walls at 0.25 m is about 112 cells, none inside or for people
    assert 108 <= occ.occupied.sum() <= 124
    for free in ([0.0, 0.0], [3.0, 1.0], [20.0, 0.0]):  # inside, inside, the person
        colrow = occ.world_to_pixel(np.array(free))
        col, row = colrow[0]
        assert not (occ.in_bounds(colrow)[0] and occ.occupied[row, col])


def test_a_towns_places_come_from_its_geometry_once(tmp_path: Path):
    cfg = load_config("cpu", None, SMALL)
    source = DistractorSource(seed=8001)
    path = build_from_geometry(source, tmp_path, cfg)
    seq = load_prepared(path)
    assert len(seq) == source.frames(cfg) == 24  # two sessions of 12
    assert seq.lidar_sc.reshape(len(seq), -1).any(axis=1).all()  # every place sees the town
    assert not seq.radar_sc.any()  # lidar places only
    stamp = path.stat().st_mtime_ns
    assert build_from_geometry(source, tmp_path, cfg) == path
    assert path.stat().st_mtime_ns == stamp  # reused
    campus = load_config("cpu", None, [*SMALL, "simulation.town_kind=campus"])
    build_from_geometry(source, tmp_path, campus)  # the same seed and grid, another town
    assert not np.array_equal(load_prepared(path).poses, seq.poses)
    wider = load_config("cpu", None, [*SMALL, "representation.max_range=60"])
    build_from_geometry(source, tmp_path, wider)
    assert load_prepared(path).config == wider.representation  # rebuilt for another grid


def test_geometry_places_are_pooled_like_simulated_ones(tmp_path: Path):
    """A town and a route through a map, each moved far from the other and shuffled."""
    _, route = hand_made_world(tmp_path)
    cfg = load_config("cpu", None, SMALL)
    sources = [DistractorSource(seed=8001), DistractorSource(route=route)]
    timer = StageTimer(2, lambda _: None)
    pool = distractor_pool(sources, tmp_path / "cache", cfg, timer, False, render="geometry")
    assert len(pool) == sum(s.frames(cfg) for s in sources) == 24 + 12
    assert set(timer.timings) == {"build town_8001", f"build {sources[1].label}"}
    assert pool.lidar_sc.reshape(len(pool), -1).any(axis=1).all()
    far = pool.poses[:, 0] > 1.5 * FAR_AWAY_M  # the second source, moved away from the first
    assert 0 < far.sum() < len(pool)
    assert not np.array_equal(far, np.sort(far))  # shuffled, so nested draws mix the sources
