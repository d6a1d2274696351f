"""`simulate`: worlds, sessions and sensors put together, one atomic dataset folder per session."""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from radar2lidar.config import SimulationConfig
from radar2lidar.datasets.base import Mount
from radar2lidar.errors import DatasetError
from radar2lidar.fingerprint import array_digest
from radar2lidar.geometry import compose
from radar2lidar.io_utils import atomic_directory, json_default, write_json_atomic
from radar2lidar.simulation.lidar import LIDAR_PRESETS, LidarModel, simulate_lidar
from radar2lidar.simulation.radar import RadarSimulator
from radar2lidar.simulation.sessions import (
    Actors,
    SessionSpec,
    session_specs,
    session_world,
    town_actors,
)
from radar2lidar.simulation.town import TownParams, generate_town, random_route
from radar2lidar.simulation.trajectory import DAY_US, SIM_EPOCH_US, Drive, pose_drive, route_drive
from radar2lidar.simulation.world import World
from radar2lidar.simulation.writers import WRITERS

LIDAR_PHASE_S = 0.013  # lidar and radar clocks are not aligned in real rigs


def _sensor_pose(vehicle: np.ndarray, mount: Mount) -> np.ndarray:
    return compose(vehicle, np.array([mount.x, mount.y, mount.yaw]))


def _lidar_to_vehicle(points: np.ndarray, mount: Mount) -> np.ndarray:
    """Level-sensor-frame points -> vehicle frame (the writer then applies the full extrinsic)."""
    c, s = np.cos(mount.yaw), np.sin(mount.yaw)
    out = points.copy()
    out[:, 0] = mount.x + c * points[:, 0] - s * points[:, 1]
    out[:, 1] = mount.y + s * points[:, 0] + c * points[:, 1]
    out[:, 2] = points[:, 2] + mount.z
    return out


def simulate_session(
    root: Path,
    cfg: SimulationConfig,
    spec: SessionSpec,
    world: World,
    actors: Actors | None,
    drive: Drive,
    *,
    progress: bool = True,
) -> dict:
    """Simulate one drive into `root` (which must be a fresh folder). Returns a summary."""
    writer = WRITERS[cfg.layout](root)
    radar_model = replace(
        writer.radar_model, sub_rays=cfg.radar_sub_rays, echo_range=cfg.radar_echo_range
    )
    radar = RadarSimulator(radar_model, spec.seed)
    lidar_model: LidarModel = LIDAR_PRESETS[cfg.lidar_model].with_columns(cfg.lidar_columns)
    lidar_rng = np.random.default_rng([spec.seed, 7300])
    radar_rate = drive.frame_rate_hz or cfg.radar_rate_hz
    radar_ts, radar_poses = drive.sample(radar_rate)
    if cfg.max_frames is not None:
        radar_ts, radar_poses = radar_ts[: cfg.max_frames], radar_poses[: cfg.max_frames]
    end = radar_ts[-1] + int(1e6 / radar_rate)
    # A strided pose file slows the radar; the lidar keeps the same scans-per-radar-frame ratio.
    lidar_rate = cfg.lidar_rate_hz * radar_rate / cfg.radar_rate_hz
    lidar_ts, lidar_poses = drive.sample(lidar_rate, LIDAR_PHASE_S)
    keep = lidar_ts <= end
    lidar_ts, lidar_poses = lidar_ts[keep], lidar_poses[keep]
    t0 = int(drive.times_us[0])
    rm, lm = writer.radar_mount, writer.lidar_mount
    bar = tqdm(
        total=len(radar_ts) + len(lidar_ts),
        disable=not progress,
        unit="frame",
        desc=f"{root.name.split('.')[1] if root.name.startswith('.') else root.name}",
    )
    nbytes = 0

    def scene(t_us: int) -> World:
        if actors is None or len(actors.speed) == 0:
            return world
        return World.concat([world, actors.world_at((t_us - t0) / 1e6)])

    # Encoding and writing run on a second thread (zlib and file I/O release the GIL), so the
    # disk overlaps the next frame's simulation; a short queue bounds the memory held.
    pending: deque[Future] = deque()

    def submit(fn, *args) -> None:
        nonlocal nbytes
        pending.append(pool.submit(fn, *args))
        while len(pending) > 4:
            nbytes += pending.popleft().result()

    with ThreadPoolExecutor(max_workers=1) as pool:
        for ts, pose in zip(radar_ts, radar_poses, strict=True):
            sp = _sensor_pose(pose, rm)
            scan = radar.sweep(scene(int(ts)), (sp[0], sp[1]), sp[2], writer.base_height + rm.z)
            submit(writer.write_radar, int(ts), scan)
            bar.update()
        for ts, pose in zip(lidar_ts, lidar_poses, strict=True):
            sp = _sensor_pose(pose, lm)
            pts = simulate_lidar(
                scene(int(ts)),
                (sp[0], sp[1]),
                sp[2],
                writer.base_height + lm.z,
                lidar_model,
                lidar_rng,
                spec.weather,
            )
            submit(writer.write_lidar, int(ts), _lidar_to_vehicle(pts, lm))
            bar.update()
        while pending:
            nbytes += pending.popleft().result()
    bar.close()
    dense = (drive.times_us >= radar_ts[0] - 1_000_000) & (drive.times_us <= end + 1_000_000)
    idx = np.nonzero(dense)[0]
    step = max(1, int(50_000 / max(1.0, float(np.median(np.diff(drive.times_us))))))  # ~20 Hz
    idx = np.unique(np.concatenate([idx[::step], idx[-1:]]))
    dense_ts, dense_poses = drive.times_us[idx], drive.poses[idx]
    writer.finish(radar_ts, radar_poses, lidar_ts, dense_ts, dense_poses)
    np.savetxt(
        root / "ground_truth_radar_poses.txt",
        np.column_stack([radar_ts, radar_poses]),
        fmt=["%d", "%.6f", "%.6f", "%.9f"],
        header="timestamp_us x y yaw (world frame)",
    )
    return {
        "radar_frames": len(radar_ts),
        "lidar_frames": len(lidar_ts),
        "bytes": nbytes,
        "lidar_model": asdict(lidar_model) | {"elevations_deg": len(lidar_model.elevations_deg)},
    }


def _as_json(obj: dict) -> dict:
    """obj as it reads back from a JSON file (tuples become lists), so records compare equal."""
    return json.loads(json.dumps(obj, default=json_default))


def _finished_session(folder: Path, record: dict) -> dict | None:
    """The summary of a session already in `folder` made from exactly `record`, else None.

    Sessions are written atomically, so a folder with a session.json is complete; one made with
    other settings or inputs (or an unreadable record) is simulated again.
    """
    try:
        saved = json.loads((folder / "session.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(saved, dict) or any(saved.get(k) != v for k, v in record.items()):
        return None
    return {k: v for k, v in saved.items() if k not in record}


def simulate(
    cfg: SimulationConfig,
    out: Path,
    *,
    map_yaml: Path | None = None,
    pose_files: Sequence[Path] = (),
    progress: bool = True,
) -> list[Path]:
    """Simulate `cfg.sessions` drives of one town (or one drive per pose file in a map).

    Writes `out/session_00`, ... (each atomically: a crash leaves no complete-looking folder),
    `out/world.json` (everything needed to reproduce the run) and returns the session folders.
    A session folder already made with the same settings and inputs is kept, so an interrupted
    run resumes with the first missing session.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    writer_cls = WRITERS[cfg.layout]
    description: dict = {
        "config": cfg.model_dump(mode="json"),
        "layout": cfg.layout,
        "reader_offset_xy": writer_cls.reader_offset,
        "utm_origin": writer_cls.utm_origin,
        "base_height": writer_cls.base_height,
    }
    # (spec, world, actors, drive, digests of the map and poses it was made from, for resuming)
    jobs: list[tuple[SessionSpec, World, Actors | None, Drive, dict]] = []
    if map_yaml is not None or cfg.world == "map":
        if map_yaml is None:
            raise DatasetError(out, "world 'map' needs a map.yaml (--map)")
        if not pose_files:
            raise DatasetError(map_yaml, "a map world needs at least one pose file (--poses)")
        from radar2lidar.datasets.occupancy_map import load_occupancy_map, load_pose_file
        from radar2lidar.simulation.map_world import map_world

        occ = load_occupancy_map(map_yaml)
        world = map_world(
            occ, cfg.seed, cfg.map_height_median, cfg.map_height_sigma, cfg.map_vegetation_share
        )
        map_digest = array_digest(occ.occupied, occ.pixel_from_world)
        specs = session_specs(
            len(pose_files), cfg.seed, cfg.speed, cfg.weather, cfg.weather_from_session
        )
        for spec, pf in zip(specs, pose_files, strict=True):
            poses = load_pose_file(pf)[:: cfg.stride]
            if cfg.max_frames is not None:
                poses = poses[: cfg.max_frames + 1]
            drive = pose_drive(
                poses, cfg.radar_rate_hz / cfg.stride, SIM_EPOCH_US + spec.index * DAY_US
            )
            inputs = {"map": map_digest, "poses": array_digest(poses)}
            jobs.append((spec, world, None, drive, inputs))
        description["world"] = {
            "kind": "map",
            "map": str(map_yaml),
            "segments": len(world),
            "pose_files": [str(p) for p in pose_files],
        }
    else:
        town = generate_town(cfg.seed, cfg.route_length, TownParams())
        route = random_route(town, cfg.route_length, cfg.seed)
        specs = session_specs(
            cfg.sessions, cfg.seed, cfg.speed, cfg.weather, cfg.weather_from_session
        )
        for spec in specs:
            drive = route_drive(
                route,
                lane_offset=spec.lane_offset,
                speed=spec.speed,
                seed=spec.seed,
                start_us=SIM_EPOCH_US + spec.index * DAY_US,
            )
            jobs.append(
                (
                    spec,
                    session_world(town, spec, town.params.parking_density),
                    town_actors(town, spec),
                    drive,
                    {},
                )
            )
        description["world"] = {
            "kind": "town",
            "route_junctions": route.tolist(),
            **town.describe(),
        }
    # Session k does not depend on how many follow it, so asking for more sessions keeps these.
    settings = {k: v for k, v in description["config"].items() if k != "sessions"}
    sessions = []
    paths = []
    for spec, world, actors, drive, inputs in jobs:
        final = out / f"session_{spec.index:02d}"
        record = _as_json({"config": settings, "spec": spec.describe(), **inputs})
        summary = _finished_session(final, record)
        if summary is None:
            with atomic_directory(final) as tmp:
                summary = simulate_session(tmp, cfg, spec, world, actors, drive, progress=progress)
                write_json_atomic(tmp / "session.json", {**record, **summary})
        elif progress:
            tqdm.write(f"{final.name}: already simulated with these settings, kept")
        sessions.append({"path": final.name, "spec": spec.describe(), **summary})
        paths.append(final)
    description["sessions"] = sessions
    write_json_atomic(out / "world.json", description)
    return paths
