"""Parked cars beside a map drive (simulation.map_parking): another day's cars, on free kerb
cells only, never in the drive's own road."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from radar2lidar.config import SimulationConfig
from radar2lidar.datasets.occupancy_map import OccupancyMap
from radar2lidar.simulation.map_world import (
    CLEAR_OF_PATH_M,
    PARKING_OFFSET_M,
    PARKING_SPACING_M,
    parked_cars,
)
from radar2lidar.simulation.world import Material


def _street() -> tuple[OccupancyMap, np.ndarray]:
    """A 100 m straight drive along x through a map of 0.25 m cells (x right along the columns,
    y up the rows) with a building block over the kerb on the left between x = 20 and 40 m."""
    occupied = np.zeros((160, 480), bool)  # y -20..20 m, x -10..110 m
    m = np.array([[4.0, 0.0, 40.0], [0.0, 4.0, 80.0]])
    occupied[80 + 12 : 80 + 24, 40 + 80 : 40 + 160] = True  # y 3-6 m: over the left kerb
    path = np.column_stack([np.linspace(0, 100, 201), np.zeros(201)])
    return OccupancyMap(occupied, m, 0.25, Path("street")), path


def _cars(share: float, seed: int = 0) -> np.ndarray:
    occ, path = _street()
    world = parked_cars(occ, path, share, np.random.default_rng(seed))
    assert (world.material == Material.CAR).all()
    return (world.a.reshape(-1, 4, 2)).mean(axis=1)  # each car's centre


def test_every_free_slot_holds_a_car_at_share_one_and_none_at_zero():
    centres = _cars(1.0)
    slots_a_side = len(np.arange(PARKING_SPACING_M / 2, 100, PARKING_SPACING_M))
    left = centres[centres[:, 1] > 0]
    right = centres[centres[:, 1] < 0]
    assert len(right) == slots_a_side  # the right kerb is free all along
    np.testing.assert_allclose(np.abs(centres[:, 1]), PARKING_OFFSET_M, atol=1e-9)
    # the block covers the left kerb from x = 20 to 40 m (a car reaches 2.6 m along the road)
    assert not ((left[:, 0] > 20 - 2.6) & (left[:, 0] < 40 + 2.6)).any()
    assert len(left) >= slots_a_side - int((20 + 2 * 2.6) / PARKING_SPACING_M) - 1
    assert len(_cars(0.0)) == 0


def test_a_share_of_the_slots_and_none_in_the_drives_own_road():
    counts = [len(_cars(0.45, seed)) for seed in range(8)]
    free = len(_cars(1.0))
    assert 0.3 * free < np.mean(counts) < 0.6 * free, counts
    occ, path = _street()
    back = np.concatenate([path, path[::-1] + (0.0, 6.0)])  # back along a road 6 m to the left
    centres = parked_cars(occ, back, 1.0, np.random.default_rng(0)).a.reshape(-1, 4, 2).mean(1)
    near = np.min(np.linalg.norm(centres[:, None] - back[None], axis=2), axis=1)
    assert near.min() >= CLEAR_OF_PATH_M > PARKING_OFFSET_M - 6.0 / 2
    # each road's slots on the side of the other lie 2 m from it, in its lane: none is kept
    # (away from the U-turn at x = 100 m, whose own slots face along the roads)
    between = (centres[:, 1] > 0) & (centres[:, 1] < 6) & (centres[:, 0] < 95)
    assert not between.any()
    assert ((centres[:, 1] > 6) | (centres[:, 1] < 0)).sum() >= 2 * 16


def test_map_parking_is_off_by_default_and_bounded():
    assert SimulationConfig().map_parking == 0.0
    try:
        SimulationConfig(map_parking=1.5)
    except ValueError as e:
        assert "map_parking" in str(e)
    else:
        raise AssertionError("map_parking=1.5 was accepted")
