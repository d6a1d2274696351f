"""The database `localize` searches: lidar scan contexts at known places, the occupancy map
around them, and each method's features of them, each built once and cached under OUT.

Three sources: a map with a route through it (rendered by the simulator's lidar along the route,
as every map benchmark does, so the lidar images match what the models were trained on), a
prepared drive, whose map is accumulated from that drive's own lidar when none is given, or a
database built straight from a map (`radar2lidar database`), which names its map.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from radar2lidar.config import Radar2LidarConfig, RepresentationConfig
from radar2lidar.datasets.occupancy_map import OccupancyMap, load_occupancy_map, load_pose_file
from radar2lidar.errors import DatasetError
from radar2lidar.fingerprint import array_digest
from radar2lidar.io_utils import savez_atomic
from radar2lidar.pipelines.stages import StageTimer
from radar2lidar.preprocessing.store import PreparedSequence, load_prepared

MIN_ROUTE_IN_MAP = 0.5  # share of route poses that must lie on the map image


@dataclass
class Database:
    prepared: PreparedSequence
    path: Path
    occupancy: OccupancyMap | None  # None: no metric refinement possible
    map_frame: bool  # poses in the map's own frame (map and route) rather than the reader's


def check_route_in_map(occ: OccupancyMap, route: Path, poses: np.ndarray) -> None:
    """A route that misses the map would render empty lidar images: stop before any work."""
    inside = occ.in_bounds(occ.world_to_pixel(poses[:, :2]))
    if inside.mean() < MIN_ROUTE_IN_MAP:
        raise DatasetError(
            route,
            f"only {inside.sum()} of {len(poses)} poses lie on the map {occ.path} "
            "(do the route and the map share one frame?)",
        )


def check_representation(path: Path, have: RepresentationConfig, want: RepresentationConfig):
    """The database must be made with the representation the model and queries use."""
    a, b = have.model_dump(), want.model_dump()
    diff = {k: (a[k], b[k]) for k in ("rings", "sectors", "max_range") if a[k] != b[k]}
    if diff:
        shown = ", ".join(f"{k} {x} (wanted {y})" for k, (x, y) in diff.items())
        raise DatasetError(path, f"was built with another representation: {shown}")


def from_map(
    map_yaml: Path,
    route: Path,
    out: Path,
    cfg: Radar2LidarConfig,
    timer: StageTimer,
    route_frames: int | None,
    progress: bool,
) -> Database:
    """The route's lidar scan contexts rendered in the map (cached under OUT/database)."""
    from radar2lidar.pipelines.map_drives import drive_pair, in_map_frame, route_prefix

    occ = load_occupancy_map(map_yaml)
    poses = load_pose_file(route)
    check_route_in_map(occ, route, poses)
    folder = out / "database"
    prefix = route_prefix(route, route_frames or len(poses), folder / "route")
    prepared = drive_pair(cfg, map_yaml, [prefix], folder, timer, max_km=None, progress=progress)
    path = in_map_frame(prepared[0], folder / "simulation")
    return Database(load_prepared(path), path, occ, map_frame=True)


def from_prepared(
    path: Path,
    map_yaml: Path | None,
    out: Path | None,
    cfg: RepresentationConfig,
    log: Callable[[str], None],
    progress: bool,
) -> Database:
    """A prepared drive, or a database built from a map; its map is `map_yaml`, else the one
    that built it, else one accumulated from the drive's lidar and cached under `out` (None: no
    map)."""
    from radar2lidar.pipelines.map_database import SOURCE_PREFIX, built_from_map, check_map
    from radar2lidar.preprocessing.lidar_map import accumulate_occupancy, save_occupancy_map

    seq = load_prepared(path)
    check_representation(path, seq.config, cfg)
    from_map = built_from_map(seq)  # `radar2lidar database`: its poses are in the map's frame
    if map_yaml is None and from_map:
        map_yaml = Path(seq.source.removeprefix(SOURCE_PREFIX))
        if not map_yaml.exists():
            log(f"no map for metric refinement ({map_yaml}, which built {path}, is gone)")
            return Database(seq, path, None, map_frame=True)
    if map_yaml is not None:
        occ = load_occupancy_map(map_yaml)
        check_map(path, seq, occ)
        return Database(seq, path, occ, map_frame=from_map)
    if out is None:
        return Database(seq, path, None, map_frame=False)
    cached = out / "database_map" / "map.yaml"
    if cached.is_file():
        return Database(seq, path, load_occupancy_map(cached), map_frame=False)
    try:
        from radar2lidar.datasets.factory import open_sequence

        source = open_sequence(seq.source)
        occ = accumulate_occupancy(source, seq.config.height_band, progress=progress)
    except DatasetError as e:
        log(f"no map for metric refinement ({e}); pass --map to refine")
        return Database(seq, path, None, map_frame=False)
    log(f"accumulated the database's lidar map from {seq.source}")
    saved = save_occupancy_map(cached.parent, occ)
    return Database(seq, path, load_occupancy_map(saved), map_frame=False)


def weights_digest(embedder) -> str:
    return hashlib.sha256(Path(embedder.weights).read_bytes()).hexdigest()[:16]


def _cached_arrays(
    path: Path | None, key: str, build: Callable[[], dict[str, np.ndarray]]
) -> dict[str, np.ndarray]:
    """The arrays saved at `path` under `key`, or `build()`'s, saved there (None: not cached):
    a stale or other key builds them again."""
    if path is not None and path.is_file():
        with np.load(path, allow_pickle=False) as z:
            if str(z["key"]) == key:
                return {name: z[name] for name in z.files if name != "key"}
    arrays = build()
    if path is not None:
        savez_atomic(path, key=np.array(key), **arrays)
    return arrays


def joint_features(embedder, db: Database, out: Path | None) -> tuple[np.ndarray, np.ndarray]:
    """(signatures, embeddings) of the database's lidar images, cached under OUT by content
    (None: not cached)."""

    def build() -> dict[str, np.ndarray]:
        emb, sigs = embedder.embeddings_and_signatures(db.prepared.lidar_images(), "lidar")
        return {"signatures": sigs, "embeddings": emb}

    key = array_digest(db.prepared.lidar_sc, extra=weights_digest(embedder))
    path = None if out is None else out / "database_features.npz"
    found = _cached_arrays(path, key, build)
    return found["signatures"], found["embeddings"]


def place_scales_cached(
    signatures: list[np.ndarray], db: Database, neighbours: int, out: Path | None
) -> list[np.ndarray]:
    """`evaluation.density.place_scales` of the database's places by each member's
    `signatures`, cached under OUT by them, the places and `neighbours` (None: not cached):
    about 20 s a member at 100,000 places."""
    from radar2lidar.evaluation.density import place_scales

    def build() -> dict[str, np.ndarray]:
        poses = db.prepared.poses
        return {"scales": np.stack([place_scales(s, poses, neighbours) for s in signatures])}

    key = array_digest(*signatures, db.prepared.poses, extra=f"k={neighbours}")
    path = None if out is None else out / "database_scales.npz"
    return list(np.atleast_2d(_cached_arrays(path, key, build)["scales"]))  # older files: [N]
