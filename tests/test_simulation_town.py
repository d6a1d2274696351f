"""Procedural town, routes and sessions: deterministic, revisiting, and changing between days."""

from __future__ import annotations

import numpy as np
import pytest

from radar2lidar.config import load_config
from radar2lidar.errors import ConfigError
from radar2lidar.geometry import path_length
from radar2lidar.simulation.jobs import town_jobs
from radar2lidar.simulation.sessions import session_specs, session_world, town_actors
from radar2lidar.simulation.town import (
    TOWN_KINDS,
    TownParams,
    generate_town,
    random_route,
    town_params,
)
from radar2lidar.simulation.trajectory import route_drive
from radar2lidar.simulation.world import Material


def test_town_is_deterministic_and_seed_dependent():
    a, b, c = generate_town(3, 2000), generate_town(3, 2000), generate_town(4, 2000)
    np.testing.assert_array_equal(a.static.a, b.static.a)
    assert a.static.a.shape != c.static.a.shape or not np.array_equal(a.static.a, c.static.a)
    kinds = set(np.unique(a.static.material).tolist())
    assert {Material.BUILDING, Material.WALL, Material.POLE, Material.CAR} <= kinds
    assert len(a.trees) > 50 and len(a.parking) > 50


def _building_sizes(town) -> tuple[np.ndarray, np.ndarray]:
    """Footprint side lengths (min, max) of each building polygon (4 walls each)."""
    walls = town.static.material == Material.BUILDING
    lengths = np.linalg.norm(town.static.b[walls, :2] - town.static.a[walls, :2], axis=1)
    sides = lengths.reshape(-1, 4)
    return sides.min(axis=1), sides.max(axis=1)


def test_town_kinds_differ_as_named_and_mixed_cycles_through_them():
    towns = {kind: generate_town(5, 1500, params) for kind, params in TOWN_KINDS.items()}
    for town in towns.values():  # every kind is drivable: a connected net and a full route
        route = random_route(town, 1500, 5)
        assert np.linalg.norm(np.diff(route, axis=0), axis=1).sum() >= 1500
    depth = {k: np.median(_building_sizes(t)[1]) for k, t in towns.items()}
    assert depth["industrial"] > 1.5 * depth["grid"]  # long sheds
    assert np.median(_building_sizes(towns["old_town"])[0]) < np.median(
        _building_sizes(towns["grid"])[0]
    )  # narrow terraced lots
    per_metre = {k: len(t.trees) / t.street_length for k, t in towns.items()}
    assert per_metre["suburb"] > per_metre["industrial"]
    assert [town_params("mixed", s) for s in range(10, 15)] == list(TOWN_KINDS.values())
    assert town_params("suburb", 3) is TOWN_KINDS["suburb"]
    assert TOWN_KINDS["grid"] == TownParams()  # the default town is the one before kinds


def test_config_town_kind_reaches_the_town_and_unknown_kinds_are_refused():
    cfg = load_config("cpu", overrides=["simulation.town_kind=industrial", "simulation.seed=5"])
    _, described = town_jobs(cfg.simulation)
    assert tuple(described["params"]["building_depth"]) == (20.0, 50.0)
    with pytest.raises(ConfigError, match="town_kind"):
        load_config("cpu", overrides=["simulation.town_kind=metropolis"])


def test_two_km_route_revisits_places_in_both_directions():
    town = generate_town(0, 2000)
    route = random_route(town, 2000, 0)
    drive = route_drive(route, lane_offset=0.0, speed=10.0, seed=0, start_us=0)
    t, poses = drive.sample(4.0)
    assert path_length(poses) > 1800
    assert 6.0 < path_length(poses) / ((t[-1] - t[0]) / 1e6) < 12.0  # ~10 m/s with slow bends
    # On the centre line, a revisit in the other direction passes within a few metres.
    xy, yaw = poses[:, :2], poses[:, 2]
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    far_in_time = np.abs(np.arange(len(t))[:, None] - np.arange(len(t))[None]) > 100
    dyaw = np.abs((yaw[:, None] - yaw[None] + np.pi) % (2 * np.pi) - np.pi)
    revisit = (d < 3.0) & far_in_time
    assert (revisit & (dyaw > 2.6)).any(axis=1).mean() > 0.1


def test_sessions_change_parked_cars_and_vegetation_not_buildings():
    town = generate_town(0, 1000)
    specs = session_specs(3, 0, 10.0, "fog", 1)
    assert [s.weather for s in specs] == ["clear", "fog", "fog"]
    assert len({round(s.lane_offset, 3) for s in specs}) == 3
    w0, w1 = (session_world(town, s, 0.45) for s in specs[:2])
    cars = lambda w: w.a[w.material == Material.CAR]  # noqa: E731
    blds = lambda w: w.a[w.material == Material.BUILDING]  # noqa: E731
    np.testing.assert_array_equal(blds(w0), blds(w1))
    assert cars(w0).shape != cars(w1).shape or not np.allclose(cars(w0), cars(w1))
    veg = lambda w: w.a[w.material == Material.VEGETATION]  # noqa: E731
    assert veg(w0).shape != veg(w1).shape or not np.allclose(veg(w0), veg(w1))
    actors = town_actors(town, specs[1])
    moved = actors.world_at(0.0).a - actors.world_at(1.0).a
    assert len(actors.speed) > 0 and np.abs(moved).max() > 0.5
