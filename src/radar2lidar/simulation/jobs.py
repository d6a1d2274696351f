"""What to simulate: one job per session of a town or a map world, plus the world's record.

Kept apart from `api.simulate` (which runs and resumes jobs) so other callers, such as the
realism check, build exactly the worlds and drives a simulation run would.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from radar2lidar.config import SimulationConfig
from radar2lidar.datasets.occupancy_map import OccupancyMap
from radar2lidar.errors import DatasetError
from radar2lidar.fingerprint import array_digest
from radar2lidar.simulation.sessions import (
    Actors,
    SessionSpec,
    session_specs,
    session_world,
    town_actors,
)
from radar2lidar.simulation.town import generate_town, random_route, town_params
from radar2lidar.simulation.trajectory import DAY_US, SIM_EPOCH_US, Drive, pose_drive, route_drive
from radar2lidar.simulation.world import World


@dataclass
class SessionJob:
    """Everything one session is simulated from."""

    spec: SessionSpec
    world: World
    actors: Actors | None
    drive: Drive
    # digests of the map and poses the session was made from: a changed input is not resumed
    inputs: dict = field(default_factory=dict)


def _session_start_us(spec: SessionSpec) -> int:
    """Sessions are a day apart, so their timestamps never overlap."""
    return SIM_EPOCH_US + spec.index * DAY_US


def town_jobs(cfg: SimulationConfig) -> tuple[list[SessionJob], dict]:
    """`cfg.sessions` drives of one route through the procedural town of `cfg.seed`.

    Returns the jobs and the world's entry for world.json.
    """
    town = generate_town(cfg.seed, cfg.route_length, town_params(cfg.town_kind, cfg.seed))
    route = random_route(town, cfg.route_length, cfg.seed)
    specs = session_specs(cfg.sessions, cfg.seed, cfg.speed, cfg.weather, cfg.weather_from_session)
    jobs = []
    for spec in specs:
        drive = route_drive(
            route,
            lane_offset=spec.lane_offset,
            speed=spec.speed,
            seed=spec.seed,
            start_us=_session_start_us(spec),
        )
        world = session_world(town, spec, town.params.parking_density)
        jobs.append(SessionJob(spec, world, town_actors(town, spec), drive))
    description = {"kind": "town", "route_junctions": route.tolist(), **town.describe()}
    return jobs, description


def world_of_map(cfg: SimulationConfig, occ: OccupancyMap) -> World:
    """The world that `simulate` extrudes from an occupancy map under `cfg`."""
    from radar2lidar.simulation.map_world import map_world

    return map_world(
        occ, cfg.seed, cfg.map_height_median, cfg.map_height_sigma, cfg.map_vegetation_share
    )


def map_jobs(
    cfg: SimulationConfig, map_yaml: Path, pose_files: Sequence[Path]
) -> tuple[list[SessionJob], dict]:
    """One drive per pose file through the world extruded from an occupancy map.

    Returns the jobs and the world's entry for world.json.
    """
    from radar2lidar.datasets.occupancy_map import load_occupancy_map, load_pose_file
    from radar2lidar.simulation.map_world import parked_cars

    if not pose_files:
        raise DatasetError(map_yaml, "a map world needs at least one pose file (--poses)")
    occ = load_occupancy_map(map_yaml)
    world = world_of_map(cfg, occ)
    map_digest = array_digest(occ.occupied, occ.pixel_from_world)
    specs = session_specs(
        len(pose_files), cfg.seed, cfg.speed, cfg.weather, cfg.weather_from_session
    )
    jobs = []
    for spec, pf in zip(specs, pose_files, strict=True):
        poses = load_pose_file(pf)[:: cfg.stride]
        if cfg.max_frames is not None:
            poses = poses[: cfg.max_frames + 1]
        drive = pose_drive(poses, cfg.radar_rate_hz / cfg.stride, _session_start_us(spec))
        inputs = {"map": map_digest, "poses": array_digest(poses)}
        day = world
        if cfg.map_parking > 0:  # this day's cars, which the map does not hold
            cars = parked_cars(
                occ, poses, cfg.map_parking, np.random.default_rng([spec.seed, 7105])
            )
            day = World.concat([world, cars])
        jobs.append(SessionJob(spec, day, None, drive, inputs))
    description = {
        "kind": "map",
        "map": str(map_yaml),
        "segments": len(world),
        "pose_files": [str(p) for p in pose_files],
    }
    return jobs, description
