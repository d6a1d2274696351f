"""Procedural town, routes and sessions: deterministic, revisiting, and changing between days."""

from __future__ import annotations

import numpy as np

from radar2lidar.geometry import path_length
from radar2lidar.simulation.sessions import session_specs, session_world, town_actors
from radar2lidar.simulation.town import generate_town, random_route
from radar2lidar.simulation.trajectory import route_drive
from radar2lidar.simulation.world import Material


def test_town_is_deterministic_and_seed_dependent():
    a, b, c = generate_town(3, 2000), generate_town(3, 2000), generate_town(4, 2000)
    np.testing.assert_array_equal(a.static.a, b.static.a)
    assert a.static.a.shape != c.static.a.shape or not np.array_equal(a.static.a, c.static.a)
    kinds = set(np.unique(a.static.material).tolist())
    assert {Material.BUILDING, Material.WALL, Material.POLE, Material.CAR} <= kinds
    assert len(a.trees) > 50 and len(a.parking) > 50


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
