"""Wrong places built straight from the worlds' geometry, for databases of 100,000 places.

Simulating and preparing a drive costs about 0.2 s a place on 2 cores, so 100,000 wrong places
would take hours. This builds the same sources (procedural towns, routes through occupancy maps)
the way `radar2lidar database` builds a map's places: each town session's static world is
rasterised to the map a lidar survey of it would give (`world_occupancy`), a route's map is
read, and every place is the map's scan context at its pose (`map_scan_contexts`), a few ms
each. These images are a different render from the simulator's, so a database of them belongs
beside true places built the same way (from their own map), not beside a simulated database.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from radar2lidar.config import Radar2LidarConfig
from radar2lidar.datasets.occupancy_map import OccupancyMap, load_occupancy_map, load_pose_file
from radar2lidar.errors import DatasetError
from radar2lidar.pipelines.distractors import DistractorSource
from radar2lidar.preprocessing.map_scan_contexts import map_scan_contexts
from radar2lidar.preprocessing.store import PreparedSequence, load_prepared, save_prepared

SOURCE_PREFIX = "geometry "  # PreparedSequence.source of places built this way


def _worlds(
    source: DistractorSource, cfg: Radar2LidarConfig, route_map: OccupancyMap | None
) -> Iterator[tuple[OccupancyMap, np.ndarray]]:
    """(map, poses) of each session or route the source gives: a town session's radar frames,
    a route's poses at the stride (in `route_map`, its map)."""
    sim = cfg.simulation
    if route_map is not None:
        yield route_map, load_pose_file(source.route)[:: sim.stride]
        return
    from radar2lidar.simulation.jobs import town_jobs
    from radar2lidar.simulation.map_world import world_occupancy

    jobs, _ = town_jobs(sim.model_copy(update={"seed": source.seed, "world": "town"}))
    for job in jobs:
        yield world_occupancy(job.world), job.drive.sample(sim.radar_rate_hz)[1]


def _settings_digest(
    source: DistractorSource, cfg: Radar2LidarConfig, route_map: OccupancyMap | None
) -> str:
    """What the source's places depend on: the simulation settings (the town, its drives), the
    representation and, for a route, its poses and its map's cells."""
    parts = [cfg.simulation.model_dump_json(), cfg.representation.digest(), source.label]
    if route_map is not None:
        from radar2lidar.pipelines.map_database import map_digest

        parts += [source.route.read_text(), map_digest(route_map)]
    return _digest(parts)


def _digest(parts: list[str]) -> str:
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]


def build_from_geometry(source: DistractorSource, cache: Path, cfg: Radar2LidarConfig) -> Path:
    """The source's places as a prepared file `cache/<label>_geometry.npz` (lidar images only;
    kept and reused while the settings it was built with hold)."""
    path = Path(cache) / f"{source.label}_geometry.npz"
    route_map = None if source.route is None else load_occupancy_map(source.map_yaml)
    digest = _settings_digest(source, cfg, route_map)
    if path.is_file() and load_prepared(path).source_digest == digest:
        return path
    poses, images = [], []
    for occ, drive in _worlds(source, cfg, route_map):
        drive = drive[: cfg.simulation.max_frames or len(drive)]  # as `DistractorSource.frames`
        poses.append(drive)
        images.append(np.stack(list(map_scan_contexts(occ, drive, cfg.representation))))
    lidar = np.concatenate(images)
    save_prepared(
        path,
        PreparedSequence(
            name=path.stem,
            source=f"{SOURCE_PREFIX}{source.label}",
            timestamps=np.arange(len(lidar), dtype=np.int64),
            poses=np.concatenate(poses),
            radar_sc=np.zeros_like(lidar),
            lidar_sc=lidar,
            config=cfg.representation,
            source_digest=digest,
        ),
    )
    return path


def places_from_map(seq: PreparedSequence, map_yaml: Path) -> PreparedSequence:
    """`seq`'s places (poses in the map's frame) with lidar images built from `map_yaml`, the
    render of the places above: the true places of a database that holds them."""
    occ = load_occupancy_map(map_yaml)
    images = np.stack(list(map_scan_contexts(occ, seq.poses, seq.config)))
    return dataclasses.replace(seq, name=f"{seq.name}_from_map", lidar_sc=images)


def map_renders(
    cfg: Radar2LidarConfig, town: Path, prepared: Sequence[Path], out: Path
) -> list[Path]:
    """The prepared sessions of the simulated town in `town` (its simulation folder, made with
    `cfg.simulation`), their lidar images rebuilt in the map's render: `out/<session>.npz`, for
    training on both renders (`training.map_render_share`). Kept while their inputs hold."""
    from radar2lidar.simulation.jobs import town_jobs
    from radar2lidar.simulation.map_world import world_occupancy

    jobs, _ = town_jobs(cfg.simulation.model_copy(update={"world": "town"}))
    if len(jobs) != len(prepared):
        have = f"{len(prepared)} prepared sessions"
        raise DatasetError(town, f"{have}, but its settings make {len(jobs)}")
    offset = json.loads((Path(town) / "world.json").read_text())["reader_offset_xy"]
    paths = []
    for job, path in zip(jobs, prepared, strict=True):
        seq, render = load_prepared(path), Path(out) / Path(path).name
        digest = _digest([cfg.simulation.model_dump_json(), seq.content_digest()])
        if not (render.is_file() and load_prepared(render).source_digest == digest):
            poses = seq.poses - np.array([offset[0], offset[1], 0.0])  # the world's frame
            occ = world_occupancy(job.world)
            images = np.stack(list(map_scan_contexts(occ, poses, seq.config)))
            replaced = {"radar_sc": np.zeros_like(images), "lidar_sc": images}
            save_prepared(
                render,
                dataclasses.replace(
                    seq, source=f"map render of {path}", source_digest=digest, **replaced
                ),
            )
        paths.append(render)
    return paths
