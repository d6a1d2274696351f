"""A localizer for a running robot: one radar scan in, one pose out, no files written.

It holds what `localize` builds once (the database, the model, every place's features) and
runs `localize`'s stages on each scan as it arrives: the place and yaw, the sequence filter
over the last scans (its state is the window's evidence and the transitions into it), metric
refinement against the map, and the accept decision. `localize` on the command line is a loop
over it, after one batched place search of all its scans (`localize_searched`).

    from radar2lidar.pipelines.localizer import Localizer

    loc = Localizer.open("prepared/KAIST02.npz", map_yaml="map.yaml")
    for scan in scans:  # radar2lidar.datasets.base.RadarScan: polar power and its bearings
        pose = loc.localize(scan)  # Pose(x, y, yaw, score, accepted, place, fitness)
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from threadpoolctl import ThreadpoolController

from radar2lidar.config import Radar2LidarConfig, load_config
from radar2lidar.datasets.base import Mount, RadarScan
from radar2lidar.localization.detections import detect
from radar2lidar.localization.registration import points_field, register
from radar2lidar.localization.sequence import SequenceFilter
from radar2lidar.pipelines import localize_database as dbs
from radar2lidar.pipelines.localize import (
    ACCEPT,
    LocalizeOptions,
    PlaceSearch,
    distinctiveness,
    poses_at,
    refine_pose,
)
from radar2lidar.preprocessing.polar_images import quantise, radar_scan_context


@dataclass(frozen=True)
class Pose:
    """A scan's pose in the database's frame, with how much to trust it."""

    x: float
    y: float
    yaw: float  # radians
    score: float  # distinctiveness of the chosen place: 0 aliased, towards 1 unique
    accepted: bool  # score at or above the method's threshold
    place: int  # the chosen database frame
    fitness: float | None = None  # of the metric refinement, when it ran


class Localizer:
    """Scans to poses, one at a time, against one database (see the module's docstring)."""

    def __init__(
        self,
        db: dbs.Database,
        search: PlaceSearch,
        opts: LocalizeOptions,
        mount: Mount = Mount(),
    ):
        self.db, self.search, self.opts, self.mount = db, search, opts, mount
        self.refines = opts.refine and db.occupancy is not None
        self.threshold = ACCEPT[opts.method] if opts.accept is None else opts.accept
        self._windows: dict = {}
        self.refine_s = 0.0  # seconds spent in metric refinement, for reports
        self._filter = SequenceFilter(db.prepared.poses) if opts.sequence > 1 else None
        # one scan's matrix products are too small to share: BLAS threads left spinning after
        # them slow the network's next forward pass threefold (62 against 22 ms a scan at
        # 10,000 places, benchmarks/bench_localizer.py), so numpy's BLAS runs on one thread here
        self._blas = ThreadpoolController()
        self.reset()

    @classmethod
    def open(
        cls,
        database: str | Path,
        checkpoint: str | Path | None = None,
        *,
        map_yaml: str | Path | None = None,
        options: LocalizeOptions | None = None,
        config: Radar2LidarConfig | None = None,
        mount: Mount = Mount(),
        cache: str | Path | None = None,
        log: Callable[[str], None] = lambda _: None,
    ) -> Localizer:
        """A prepared database (`prepare`'s .npz; its map is `map_yaml`, or none and no
        refinement), the model (`checkpoint`, else the shipped one) and the options of
        `localize`. `cache` keeps the database's features (and a map accumulated from its
        drive's lidar, when no map is given) between runs, as `localize --out` does; without
        it and without a map, poses are not refined."""
        opts = options or LocalizeOptions()
        cfg = config or load_config("cpu")  # as `localize` defaults to
        cache_dir = None if cache is None else Path(cache)
        if cache_dir is not None:
            cache_dir.mkdir(parents=True, exist_ok=True)
        map_path = None if map_yaml is None else Path(map_yaml)
        db = dbs.from_prepared(Path(database), map_path, cache_dir, cfg.representation, log, False)
        embedder = None
        if opts.method == "joint":
            from radar2lidar.inference.embedder import load_embedder
            from radar2lidar.inference.pretrained import joint_run

            run = joint_run(None if checkpoint is None else Path(checkpoint), log=log)
            embedder = load_embedder(run)
        return cls(db, PlaceSearch(db, opts, embedder, cache_dir, cfg.evaluation), opts, mount)

    def reset(self) -> None:
        """Forget the scans seen so far (the sequence filter's window and the odometry)."""
        window = max(1, self.opts.sequence)
        self._likelihoods: deque[np.ndarray] = deque(maxlen=window)  # [S] per scan
        self._moves: deque = deque(maxlen=window - 1)  # the transition into each but the first
        self._steps: deque[float] = deque(maxlen=window)
        self._last_points: np.ndarray | None = None
        self._motion = np.zeros(3)

    def localize(self, scan: RadarScan, step_m: float | None = None) -> Pose:
        """The pose of one scan. `step_m` is the distance driven since the previous scan (from
        odometry); without it, and where the sequence filter or refinement needs them, the
        scan's detections are registered to the previous scan's."""
        with self._blas.limit(limits=1, user_api="blas"):
            cfg = self.db.prepared.config
            image = quantise(radar_scan_context(scan, cfg))[None]
            dist, features = self.search.distances(image)
            points = None
            if self.refines or (self.opts.sequence > 1 and step_m is None):
                points = detect(
                    scan, self.mount, self.opts.detector, self.opts.per_azimuth, cfg.max_range
                )
            return self.localize_searched(dist, features, points, step_m)

    def localize_searched(
        self,
        dist: np.ndarray,
        features: np.ndarray,
        points: np.ndarray | None,
        step_m: float | None = None,
    ) -> Pose:
        """The stages after the place search, for one scan searched already: `dist` and
        `features` are its row of `PlaceSearch.distances` (one scan's slice of a batch, as
        `localize` on the command line searches its scans), `points` its detections."""
        if step_m is None and points is not None and self._last_points is not None:
            self._motion = register(points_field(self._last_points), points, self._motion).pose
            step_m = float(np.hypot(self._motion[0], self._motion[1]))
        self._last_points = points
        chosen = np.argmin(dist, axis=1)
        if self._filter is not None:
            step = 0.0 if step_m is None or not self._steps else float(step_m)
            if self._steps:
                self._moves.append(self._filter.transition(step))
            self._steps.append(step)
            self._likelihoods.append(self._filter.likelihood(dist)[0])
            if len(self._steps) > 1:
                place, _ = self._filter.choose(
                    np.stack(self._likelihoods), list(self._moves), np.array(self._steps), dist[0]
                )
                chosen = np.array([place])
        pose = poses_at(self.db, chosen, self.search.shifts(features, chosen))[0]
        score = float(distinctiveness(dist, chosen, self.db.prepared.poses)[0])
        fitness = None
        if self.refines:
            t = time.perf_counter()
            pose, fitness = refine_pose(self.db, self._windows, points, pose)
            self.refine_s += time.perf_counter() - t
        x, y, yaw = (float(v) for v in pose)
        return Pose(x, y, yaw, score, score >= self.threshold, int(chosen[0]), fitness)
