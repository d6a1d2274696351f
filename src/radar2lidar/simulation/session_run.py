"""One session simulated into a fresh folder: when each sensor fires, the scene then, the radar
and lidar streams, and their writing on a second thread.

Apart from `api` (which builds the jobs, resumes and spreads them over processes) because this
is what imports the sensors' compiled kernels: `simulate`'s main process leaves that to its
workers.
"""

from __future__ import annotations

import functools
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass, replace
from itertools import chain
from pathlib import Path

import numpy as np
from tqdm import tqdm

from radar2lidar.config import SimulationConfig
from radar2lidar.datasets.base import Mount
from radar2lidar.geometry import compose
from radar2lidar.io_utils import spawn_pool
from radar2lidar.simulation.lidar import LIDAR_PRESETS, LidarModel, simulate_lidar
from radar2lidar.simulation.radar import RadarSimulator
from radar2lidar.simulation.radar_model import RANDOMISED_RANGES, calibrated, randomised
from radar2lidar.simulation.rosbag_writer import Rosbag1Writer
from radar2lidar.simulation.sessions import Actors, SessionSpec
from radar2lidar.simulation.trajectory import Drive
from radar2lidar.simulation.world import World
from radar2lidar.simulation.writers import WRITERS, BoreasWriter, MulRanWriter, OxfordWriter

LIDAR_PHASE_S = 0.013  # lidar and radar clocks are not aligned in real rigs
# A second process takes 1-2 s to start and receive the world, what about 200 lidar scans of a
# map world cost: shorter sessions keep their lidar in the radar's process.
LIDAR_APART_MIN_FRAMES = 200
Writer = MulRanWriter | OxfordWriter | BoreasWriter | Rosbag1Writer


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


@dataclass(frozen=True)
class _Schedule:
    """When each sensor fires during a session, and where the vehicle is then."""

    radar_ts: np.ndarray
    radar_poses: np.ndarray
    lidar_ts: np.ndarray
    lidar_poses: np.ndarray
    end_us: int  # when the last radar sweep ends


def _sensor_schedule(cfg: SimulationConfig, drive: Drive) -> _Schedule:
    """Radar frames at the drive's own rate (capped by `max_frames`), lidar scans until the last
    sweep ends; a pose drive fixes the radar rate so its poses are hit exactly."""
    radar_rate = drive.frame_rate_hz or cfg.radar_rate_hz
    radar_ts, radar_poses = drive.sample(radar_rate)
    if cfg.max_frames is not None:
        radar_ts, radar_poses = radar_ts[: cfg.max_frames], radar_poses[: cfg.max_frames]
    end = radar_ts[-1] + int(1e6 / radar_rate)
    # A strided pose file slows the radar; the lidar keeps the same scans-per-radar-frame ratio.
    lidar_rate = cfg.lidar_rate_hz * radar_rate / cfg.radar_rate_hz
    lidar_ts, lidar_poses = drive.sample(lidar_rate, LIDAR_PHASE_S)
    keep = lidar_ts <= end
    return _Schedule(radar_ts, radar_poses, lidar_ts[keep], lidar_poses[keep], end)


def _scene_at(world: World, actors: Actors | None, t0_us: int) -> Callable[[int], World]:
    """The world with the moving actors where they are at a timestamp (seconds from `t0_us`)."""

    def scene(t_us: int) -> World:
        if actors is None or len(actors.speed) == 0:
            return world
        return World.concat([world, actors.world_at((t_us - t0_us) / 1e6)])

    return scene


Frame = tuple[Callable[[int, np.ndarray], int], int, np.ndarray]  # (writer method, t_us, data)


def _radar_frames(
    writer: Writer, radar: RadarSimulator, scene: Callable[[int], World], sched: _Schedule
) -> Iterator[Frame]:
    """Radar sweeps, simulated lazily so each one overlaps the previous one's writing."""
    rm = writer.radar_mount
    for ts, pose in zip(sched.radar_ts, sched.radar_poses, strict=True):
        sp = _sensor_pose(pose, rm)
        scan = radar.sweep(scene(int(ts)), (sp[0], sp[1]), sp[2], writer.base_height + rm.z)
        yield writer.write_radar, int(ts), scan


def _lidar_frames(
    writer: Writer,
    model: LidarModel,
    rng: np.random.Generator,
    weather: str,
    scene: Callable[[int], World],
    sched: _Schedule,
) -> Iterator[Frame]:
    """Lidar scans in the vehicle frame, simulated lazily like `_radar_frames`."""
    lm = writer.lidar_mount
    for ts, pose in zip(sched.lidar_ts, sched.lidar_poses, strict=True):
        sp = _sensor_pose(pose, lm)
        pts = simulate_lidar(
            scene(int(ts)), (sp[0], sp[1]), sp[2], writer.base_height + lm.z, model, rng, weather
        )
        yield writer.write_lidar, int(ts), _lidar_to_vehicle(pts, lm)


def _write_in_background(frames: Iterable[Frame], bar: tqdm) -> int:
    """Write `frames` on a second thread and return the bytes written.

    Encoding and writing release the GIL (zlib, file I/O), so the disk overlaps the next
    frame's simulation; a short queue bounds the memory held.
    """
    nbytes = 0
    pending: deque[Future] = deque()
    with ThreadPoolExecutor(max_workers=1) as pool:
        for write, ts, data in frames:
            pending.append(pool.submit(write, ts, data))
            while len(pending) > 4:
                nbytes += pending.popleft().result()
            bar.update()
        while pending:
            nbytes += pending.popleft().result()
    return nbytes


def _dense_poses(drive: Drive, sched: _Schedule) -> tuple[np.ndarray, np.ndarray]:
    """The drive at ~20 Hz from 1 s before the first sweep to 1 s after the last one: the
    ground truth readers interpolate, kept small but covering every sensor timestamp."""
    t = drive.times_us
    idx = np.nonzero((t >= sched.radar_ts[0] - 1_000_000) & (t <= sched.end_us + 1_000_000))[0]
    step = max(1, int(50_000 / max(1.0, float(np.median(np.diff(t))))))
    idx = np.unique(np.concatenate([idx[::step], idx[-1:]]))
    return t[idx], drive.poses[idx]


def _progress_name(root: Path) -> str:
    """`session_00` for both the final folder and its hidden atomic twin `.session_00.<tmp>`."""
    return root.name.split(".")[1] if root.name.startswith(".") else root.name


def _session_parts(root: Path, cfg: SimulationConfig, world: World, actors, drive: Drive):
    """The writer, the schedule and the scene of a session: what each sensor's stream needs."""
    writer = WRITERS[cfg.layout](root)
    return writer, _sensor_schedule(cfg, drive), _scene_at(world, actors, int(drive.times_us[0]))


def _lidar_model(cfg: SimulationConfig) -> LidarModel:
    return LIDAR_PRESETS[cfg.lidar_model].with_columns(cfg.lidar_columns)


def _lidar_stream(parts: tuple, cfg: SimulationConfig, spec: SessionSpec) -> Iterator[Frame]:
    """The session's lidar scans. They draw from their own generator, so they come out the
    same whichever process simulates them."""
    writer, sched, scene = parts
    rng = np.random.default_rng([spec.seed, 7300])
    return _lidar_frames(writer, _lidar_model(cfg), rng, spec.weather, scene, sched)


def _simulate_lidar_apart(
    root: Path,
    cfg: SimulationConfig,
    spec: SessionSpec,
    world: World,
    actors,
    drive: Drive,
    progress: bool,
    position: int,
) -> int:
    """A session's lidar scans written into `root` by a process of their own; returns bytes."""
    parts = _session_parts(root, cfg, world, actors, drive)
    n, desc = len(parts[1].lidar_ts), f"{_progress_name(root)} lidar"
    with tqdm(total=n, unit="frame", desc=desc, position=position, disable=not progress) as bar:
        return _write_in_background(_lidar_stream(parts, cfg, spec), bar)


def simulate_session(
    root: Path,
    cfg: SimulationConfig,
    spec: SessionSpec,
    world: World,
    actors: Actors | None,
    drive: Drive,
    *,
    progress: bool = True,
    position: int = 0,
    bar_class: Callable[..., tqdm] | None = None,
    lidar_apart: bool = False,
) -> dict:
    """Simulate one drive into `root` (which must be a fresh folder). Returns a summary.
    `position` is the progress bar's line, when several sessions run at once; `bar_class`
    replaces tqdm with a tqdm-like class (a Ray task's `cluster.TaskBar`). `lidar_apart` runs
    the lidar of a long session in a second process while this one runs the radar (for a core
    left idle by too few sessions); the files written are the same."""
    parts = _session_parts(root, cfg, world, actors, drive)
    writer, sched, scene = parts
    radar_model = replace(
        calibrated(writer.radar_model, cfg.radar_model),
        sub_rays=cfg.radar_sub_rays,
        echo_range=cfg.radar_echo_range,
    )
    if cfg.radar_randomise:
        radar_model = randomised(radar_model, np.random.default_rng([spec.seed, 5150]))
    radar = RadarSimulator(radar_model, spec.seed)
    radar_frames = _radar_frames(writer, radar, scene, sched)
    make_bar = bar_class or functools.partial(tqdm, disable=not progress)
    if lidar_apart and len(sched.lidar_ts) >= LIDAR_APART_MIN_FRAMES:
        with spawn_pool(1) as pool:
            lidar_bytes = pool.submit(
                _simulate_lidar_apart, root, cfg, spec, world, actors, drive, progress,
                position + 1,
            )  # fmt: skip
            desc = f"{_progress_name(root)} radar"
            with make_bar(
                total=len(sched.radar_ts), unit="frame", desc=desc, position=position
            ) as bar:
                nbytes = _write_in_background(radar_frames, bar) + lidar_bytes.result()
    else:
        bar = make_bar(
            total=len(sched.radar_ts) + len(sched.lidar_ts),
            unit="frame",
            desc=_progress_name(root),
            position=position,
        )
        nbytes = _write_in_background(chain(radar_frames, _lidar_stream(parts, cfg, spec)), bar)
        bar.close()
    dense_ts, dense_poses = _dense_poses(drive, sched)
    writer.finish(sched.radar_ts, sched.radar_poses, sched.lidar_ts, dense_ts, dense_poses)
    np.savetxt(
        root / "ground_truth_radar_poses.txt",
        np.column_stack([sched.radar_ts, sched.radar_poses]),
        fmt=["%d", "%.6f", "%.6f", "%.9f"],
        header="timestamp_us x y yaw (world frame)",
    )
    lidar_model = _lidar_model(cfg)
    return {
        "radar_frames": len(sched.radar_ts),
        "lidar_frames": len(sched.lidar_ts),
        "bytes": nbytes,
        "lidar_model": asdict(lidar_model) | {"elevations_deg": len(lidar_model.elevations_deg)},
        "radar_randomised": {k: getattr(radar_model, k) for k in RANDOMISED_RANGES}
        if cfg.radar_randomise
        else None,
    }
