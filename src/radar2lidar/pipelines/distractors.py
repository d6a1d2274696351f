"""Wrong places for a database: lidar scan contexts of worlds other than the benchmark's map.

A real city holds tens of thousands of places of every kind, and a descriptor that finds the
place among 750 can lose it among 10,000. The wrong places come from procedural towns (`town:SEED`,
seeds no model trained on) and from other real road layouts: a pose file of a route through an
occupancy map (its `map.yaml` beside it), re-driven with the simulated lidar, so that they are
rendered like the benchmark's own database. Each source is simulated and prepared once into the
cache folder and reused. Draws are nested: the first N of a fixed shuffle of every source's
frames, so a larger N only adds places. For databases of 100,000 places the same sources can be
built from their geometry instead (`geometry_places`, `render="geometry"`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from radar2lidar.config import Radar2LidarConfig
from radar2lidar.errors import ConfigError, DatasetError
from radar2lidar.pipelines.stages import StageTimer, prepare_all
from radar2lidar.preprocessing.store import PreparedSequence, load_prepared
from radar2lidar.vocabulary import Render

# seeds no command, recipe or measurement of the project had used when these were chosen
# (demo 0, pretrain 100-103, issue 22's measurements 9001-9002), and the real KAIST routes
DEFAULT_TOWN_SEEDS = (7001, 7002, 7003, 7004, 7005)
DEFAULT_ROUTES = ("kaist/poses_kaist01.txt", "kaist/poses_kaist02.txt", "kaist/poses_kaist03.txt")
FAR_AWAY_M = 1e8  # each source's places are moved this far apart (and from every query)
SHUFFLE_SEED = 0


@dataclass(frozen=True)
class DistractorSource:
    """A procedural town (`seed`) or a route through an occupancy map (`route`)."""

    seed: int | None = None
    route: Path | None = None

    @property
    def label(self) -> str:
        if self.route is None:
            return f"town_{self.seed}"
        return f"{self.route.parent.name}_{self.route.stem}"

    @property
    def map_yaml(self) -> Path:
        assert self.route is not None
        return self.route.with_name("map.yaml")

    def frames(self, cfg: Radar2LidarConfig) -> int:
        """How many places this source gives under `cfg` (before simulating it)."""
        sim = cfg.simulation
        if self.route is None:
            from radar2lidar.simulation.jobs import town_jobs

            jobs, _ = town_jobs(sim.model_copy(update={"seed": self.seed, "world": "town"}))
            counts = [len(job.drive.sample(sim.radar_rate_hz)[0]) for job in jobs]
        else:
            from radar2lidar.datasets.occupancy_map import load_pose_file

            counts = [len(load_pose_file(self.route)[:: sim.stride])]
        cap = sim.max_frames or max(counts)
        return sum(min(c, cap) for c in counts)


def parse_source(spec: str, maps: Path | None = None) -> DistractorSource:
    """`town:SEED`, or a pose file with its `map.yaml` beside it (relative to `maps` if not
    found as given); a one-line error names a source that does not exist."""
    if spec.startswith("town:"):
        try:
            return DistractorSource(seed=int(spec[5:]))
        except ValueError:
            raise ConfigError(f"distractor source {spec!r}: a town's seed is an integer") from None
    route = Path(spec)
    if not route.is_file() and maps is not None and (maps / spec).is_file():
        route = maps / spec
    if not route.is_file():
        raise DatasetError(route, "distractor source not found (town:SEED or a pose file)")
    if not route.with_name("map.yaml").is_file():
        raise DatasetError(route, "distractor route has no map.yaml beside it")
    return DistractorSource(route=route)


def default_sources(maps: Path) -> list[DistractorSource]:
    """The default towns and, when the maps folder holds them, the KAIST routes."""
    routes = [maps / r for r in DEFAULT_ROUTES if (maps / r).is_file()]
    return [
        *(DistractorSource(seed=s) for s in DEFAULT_TOWN_SEEDS),
        *(DistractorSource(route=r) for r in routes),
    ]


def check_capacity(sources: Sequence[DistractorSource], n: int, cfg: Radar2LidarConfig) -> None:
    """One-line error when the sources cannot give `n` places under this configuration."""
    available = sum(s.frames(cfg) for s in sources)
    if n > available:
        names = ", ".join(s.label for s in sources)
        raise ConfigError(
            f"--distractors {n}: the sources give only {available} places ({names}); "
            "add --distractor-source town:SEED or a route"
        )


def build_source(
    source: DistractorSource, cache: Path, cfg: Radar2LidarConfig, timer: StageTimer,
    progress: bool, render: Render = "simulated",
) -> list[Path]:  # fmt: skip
    """Simulate and prepare one source into `cache/<label>`, or build it from its geometry
    (`geometry_places`); kept and reused on re-runs."""
    from radar2lidar.pipelines.map_drives import drive_pair
    from radar2lidar.simulation.api import simulate

    if render == "geometry":
        from radar2lidar.pipelines.geometry_places import build_from_geometry

        return [timer(f"build {source.label}", lambda: build_from_geometry(source, cache, cfg))]
    folder = cache / source.label
    if source.route is not None:
        return drive_pair(
            cfg, source.map_yaml, [source.route], folder, timer, max_km=None, progress=progress
        )
    sim = cfg.simulation.model_copy(update={"seed": source.seed, "world": "town"})
    sessions = timer(
        f"simulate {source.label}", lambda: simulate(sim, folder / "simulation", progress=progress)
    )
    return timer(
        f"prepare {source.label}",
        lambda: prepare_all(cfg, sessions, folder / "prepared", progress),
    )


def distractor_pool(
    sources: Sequence[DistractorSource],
    cache: Path,
    cfg: Radar2LidarConfig,
    timer: StageTimer,
    progress: bool = True,
    render: Render = "simulated",
) -> PreparedSequence:
    """Every frame of every source, each source moved `FAR_AWAY_M` from the others, in the
    fixed shuffled order that nested draws take their first N from."""
    parts = []
    for k, source in enumerate(sources):
        for path in build_source(source, Path(cache), cfg, timer, progress, render):
            seq = load_prepared(path)
            poses = seq.poses.copy()
            poses[:, :2] += FAR_AWAY_M * (k + 1) - seq.poses[:, :2].min(axis=0)
            parts.append((seq, poses))
    if not parts:
        raise ConfigError("no distractor sources to draw wrong places from")
    order = np.random.default_rng(SHUFFLE_SEED).permutation(sum(len(s) for s, _ in parts))
    first = parts[0][0]
    return PreparedSequence(
        name="distractors",
        source=", ".join(s.label for s in sources),
        timestamps=np.concatenate([s.timestamps for s, _ in parts])[order],
        poses=np.concatenate([p for _, p in parts])[order],
        radar_sc=np.concatenate([s.radar_sc for s, _ in parts])[order],
        lidar_sc=np.concatenate([s.lidar_sc for s, _ in parts])[order],
        config=first.config,
    )


def with_distractors(db: PreparedSequence, pool: PreparedSequence, n: int) -> PreparedSequence:
    """The database followed by the pool's first `n` places (its own frames keep their rows)."""
    if n > len(pool):
        raise ConfigError(f"--distractors {n}: the sources gave only {len(pool)} places")
    if n == 0:
        return db
    if pool.radar_sc.shape[1:] != db.radar_sc.shape[1:]:
        raise DatasetError(pool.source, f"polar grid differs from the database's ({db.name})")
    extra = pool.select(np.arange(n), "distractors")
    return PreparedSequence(
        name=f"{db.name}+{n}",
        source=db.source,
        timestamps=np.concatenate([db.timestamps, extra.timestamps]),
        poses=np.concatenate([db.poses, extra.poses]),
        radar_sc=np.concatenate([db.radar_sc, extra.radar_sc]),
        lidar_sc=np.concatenate([db.lidar_sc, extra.lidar_sc]),
        config=db.config,
    )
