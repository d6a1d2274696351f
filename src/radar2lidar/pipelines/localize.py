"""`localize`: radar scans to metric poses in a lidar map, stage by stage, into OUT.

1. place: a shortlist of places, re-ranked by the shift search of the learned embeddings plus
   a weighted Scan Context distance, as `evaluate`'s re-rankings do (or exhaustive Scan
   Context). The shortlist comes from scoring every place by the embeddings'
   low-pass correlation (`coarse`, as Joint + exhaustive re-rank does), or from the signature's
   nearest (`signature`, as Joint + re-rank does), which loses real scans' places among
   thousands of wrong ones (issue 22);
2. yaw: the best shift against the chosen place, refined below a sector;
3. sequence (optional): a Bayes filter over places along the last N scans' motion;
4. metric refinement (optional): radar detections registered to the occupancy map;
5. accept or reject each pose by its score.
Each stage's poses are scored when the queries have ground truth, so the summary shows what
every stage adds.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from tqdm import tqdm

from radar2lidar.config import EvaluationConfig, Radar2LidarConfig
from radar2lidar.datasets.base import Sequence
from radar2lidar.datasets.factory import open_sequence
from radar2lidar.datasets.occupancy_map import load_pose_file
from radar2lidar.errors import DatasetError
from radar2lidar.evaluation.localization import accepted_pr, localization_metrics, pose_errors
from radar2lidar.evaluation.member_shortlist import member_columns, member_shortlist
from radar2lidar.evaluation.rerank import ScanContextTerm, shift_to_yaw
from radar2lidar.io_utils import (
    locks_output,
    write_csv_atomic,
    write_json_atomic,
    write_text_atomic,
)
from radar2lidar.localization.detections import Detector, detect
from radar2lidar.localization.matching import correlate, unit_spectra
from radar2lidar.localization.registration import map_window, points_field, register
from radar2lidar.localization.sequence import sequence_filter, step_lengths
from radar2lidar.pipelines import localize_database as dbs
from radar2lidar.pipelines.descriptors import model_settings
from radar2lidar.pipelines.stages import StageTimer
from radar2lidar.preprocessing.polar_images import quantise, radar_scan_context

Method = Literal["joint", "scan-context"]
LOCALIZE_METHODS: tuple[str, ...] = ("joint", "scan-context")
Shortlist = Literal["coarse", "signature"]
SHORTLISTS: tuple[str, ...] = ("coarse", "signature")
RECALL_M = (3.0, 5.0, 10.0)
WINDOW_SNAP_M = 20.0  # map windows are centred on this grid, so scans share them
# accept thresholds per method, set on simulated towns only: the right town against another
# (docs/benchmarks.md); the methods' distinctiveness differs in scale. Joint's keeps as many
# wrong-town scans out as 0.15 did before Scan Context's term, for the shipped model
ACCEPT = {"joint": 0.15, "scan-context": 0.08}
APART_M = 25.0  # a place this far from the chosen one is another place


@dataclass
class LocalizeOptions:
    method: Method = "joint"
    shortlist: Shortlist = "coarse"  # Joint's first stage (evaluation.exhaustive_rerank)
    candidates: int | None = None  # shortlist length re-ranked (0: all; None: the config's)
    refine: bool = True
    detector: Detector = "k-strongest"
    per_azimuth: int = 12  # detections kept per azimuth
    sequence: int = 1  # scans fused by the filter (1: single scan)
    accept: float | None = None  # distinctiveness below which poses are rejected (None: ACCEPT)
    correct_m: float = 3.0  # a pose this close to the truth is correct (PR, errors)
    figure_scan: int | None = None  # the scan drawn onto the map (default: the middle one)


@dataclass
class Queries:
    seq: Sequence
    images: np.ndarray  # uint8 [Q, R, S] radar scan contexts
    detections: list[np.ndarray] | None  # [N_i, 2] vehicle-frame points per scan, if needed
    truth: np.ndarray | None  # [Q, 3] in the database's frame, when known
    truth_source: str


def _truth(
    seq: Sequence, gps: Path | None, route: np.ndarray, db: dbs.Database
) -> tuple[np.ndarray | None, str]:
    """Ground truth in the database's frame: the GPS track fitted to the whole `route`, or the
    reader's poses (moved into the map frame for a simulated drive that records its offset)."""
    if gps is not None:
        from radar2lidar.pipelines.real_radar import gps_truth

        return gps_truth(seq, gps, route)[0], f"GPS {gps} fitted to the route"
    try:
        poses = np.asarray(seq.poses, np.float64).copy()
    except DatasetError:
        return None, "none (the query holds no poses)"
    world = seq.root.parent / "world.json"
    if db.map_frame and world.is_file():
        poses[:, :2] -= json.loads(world.read_text())["reader_offset_xy"]
        return poses, f"reader poses less the simulation's offset ({world})"
    return poses, "reader poses"


def _per_scan(seq: Sequence, fn: Callable[[Any], Any], desc: str, progress: bool) -> list:
    """`fn(scan)` of every radar scan in order, read on a few threads (decoding and the
    numpy work release the GIL)."""
    with ThreadPoolExecutor(min(4, os.cpu_count() or 1)) as pool:
        jobs = pool.map(lambda i: fn(seq.radar(i)), range(len(seq)))
        return list(tqdm(jobs, total=len(seq), desc=desc, disable=not progress, leave=False))


def read_detections(seq: Sequence, opts: LocalizeOptions, max_range: float, progress: bool):
    """Every scan's radar detections [N_i, 2] in the vehicle frame."""
    return _per_scan(
        seq,
        lambda scan: detect(scan, seq.radar_mount, opts.detector, opts.per_azimuth, max_range),
        "detections",
        progress,
    )


def read_queries(
    seq: Sequence,
    db: dbs.Database,
    truth_from: tuple[Path | None, np.ndarray],
    opts: LocalizeOptions,
    progress: bool,
    with_detections: bool,
) -> Queries:
    """Every scan's radar scan context (and detections, when asked), and the truth if any."""
    cfg = db.prepared.config
    images = _per_scan(seq, lambda scan: quantise(radar_scan_context(scan, cfg)), "scans", progress)
    points = read_detections(seq, opts, cfg.max_range, progress) if with_detections else None
    truth, source = _truth(seq, *truth_from, db)
    return Queries(seq, np.stack(images), points, truth, source)


def shortlist_length(opts: LocalizeOptions, ev: EvaluationConfig, embedder=None) -> int:
    """Places re-ranked by shift search: the option's, else as `evaluate` re-ranks each
    shortlist (the signature's: the Joint model's own length, unless the settings give one)."""
    if opts.candidates is not None:
        return opts.candidates
    if opts.shortlist == "coarse":
        return ev.exhaustive_candidates
    return ev.rerank_length(model_settings(embedder))


class PlaceSearch:
    """Every place's features, built once, so that each batch of scans (or each scan of a
    running robot) costs only its own search: (match distance to every place [Q, M], inf where
    not a candidate), and the sub-sector shift against a chosen place."""

    def __init__(
        self,
        db: dbs.Database,
        opts: LocalizeOptions,
        embedder,
        cache: Path | None,
        evaluation: EvaluationConfig,
    ):
        self.method, self.evaluation = opts.method, evaluation
        self.sectors, self.places = db.prepared.config.sectors, len(db.prepared)
        self.embedder = embedder
        candidates = shortlist_length(opts, evaluation, embedder)
        self.k = self.places if candidates <= 0 else min(candidates, self.places)
        self.scan_contexts = db.prepared.lidar_sc  # Scan Context's, or its term in Joint's distance
        if opts.method == "scan-context":
            self.spectra = unit_spectra(self.scan_contexts)
            return
        from radar2lidar.evaluation.exhaustive_rerank import coarse_index

        self.signatures, features = dbs.joint_features(embedder, db, cache)
        self.spectra = unit_spectra(features)
        self.coarse = self.scales = None
        if opts.shortlist == "coarse" and self.k < self.places:
            self.coarse = coarse_index(features)
        elif evaluation.density_neighbours and self.k < self.places:
            members = member_columns(self.signatures, embedder.members)
            self.scales = dbs.place_scales_cached(members, db, evaluation.density_neighbours, cache)

    def distances(self, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(distance to every place [Q, M] of uint8 radar images [Q, R, S], and what `shifts`
        takes of them: their scan contexts, or their embeddings)."""
        if self.method == "scan-context":
            from radar2lidar.baselines.scan_context import sc_distance_matrix

            return sc_distance_matrix(images, self.scan_contexts).astype(np.float64), images
        q_feat, q_sig = self.embedder.embeddings_and_signatures(images / np.float32(255), "radar")
        if self.coarse is None:  # the signature's index (and its rescaling), as in `evaluate`
            cand = self._signature_shortlist(q_sig)
        else:  # every place scored by the embeddings' low-pass correlation
            cand = np.argpartition(-self.coarse.scores(q_feat), self.k - 1, axis=1)[:, : self.k]
        d, _ = correlate(q_feat, self.spectra, self.sectors, cand)
        weight = self.evaluation.rerank_scan_context_weight
        if weight > 0:
            d += ScanContextTerm(images, self.scan_contexts, weight).distances(cand)
        dist = np.full((len(q_feat), self.places), np.inf)
        np.put_along_axis(dist, cand, d, axis=1)
        return dist, q_feat

    def _signature_shortlist(self, q_sig: np.ndarray) -> np.ndarray:
        first = member_shortlist(
            self.signatures, q_sig, self.embedder.members, self.k, self.evaluation, self.scales
        )
        return first.ranking[:, : self.k]

    def shifts(self, features: np.ndarray, chosen: np.ndarray) -> np.ndarray:
        """The sub-sector shift of each query [Q] against its chosen place."""
        return correlate(features, self.spectra, self.sectors, chosen[:, None])[1][:, 0]


def distinctiveness(
    dist: np.ndarray, chosen: np.ndarray, places_xy: np.ndarray, apart_m: float = APART_M
) -> np.ndarray:
    """How much better each scan's chosen place matches than the best place `apart_m` away,
    relative to that: 0 when another part of the map fits as well (an unknown or aliased
    place), towards 1 when only here fits. A ratio, so it holds across distance scales."""
    xy = np.asarray(places_xy)[:, :2]
    far = np.hypot(*(xy[None, :, :] - xy[chosen][:, None, :]).transpose(2, 0, 1)) > apart_m
    rows = np.arange(len(chosen))
    best = dist[rows, chosen]
    other = np.where(far & np.isfinite(dist), dist, np.inf).min(axis=1)
    other = np.where(np.isfinite(other), other, 1.0)  # no candidate elsewhere: the worst match
    score = (other - best) / np.maximum(other, 1e-9)
    return np.clip(np.where(np.isfinite(best), score, 0.0), 0.0, 1.0)


def poses_at(db: dbs.Database, chosen: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """Each scan at its chosen place, turned by the yaw its shift gives."""
    place = db.prepared.poses[chosen]
    yaw = place[:, 2] + shift_to_yaw(shift, db.prepared.config.sectors)
    return np.column_stack([place[:, :2], np.arctan2(np.sin(yaw), np.cos(yaw))])


def refine_pose(
    db: dbs.Database, windows: dict, points: np.ndarray, initial: np.ndarray
) -> tuple[np.ndarray, float]:
    """(refined pose [3], fitness) of one scan's detections; `windows` caches the map's
    distance fields, made per window on a WINDOW_SNAP_M grid that neighbouring scans share."""
    key = tuple(np.round(initial[:2] / WINDOW_SNAP_M).astype(int).tolist())
    if key not in windows:
        radius = db.prepared.config.max_range + 10.0 + WINDOW_SNAP_M  # covers the search too
        windows[key] = map_window(db.occupancy, np.array(key) * WINDOW_SNAP_M, radius)
    reg = register(windows[key], points, initial)
    return reg.pose, reg.fitness


def registered_steps(detections: list[np.ndarray]) -> np.ndarray:
    """Distance moved between scans by scan-to-scan registration, when no odometry exists."""
    steps, motion = np.zeros(len(detections)), np.zeros(3)
    for t in range(1, len(detections)):
        motion = register(points_field(detections[t - 1]), detections[t], motion).pose
        steps[t] = float(np.hypot(motion[0], motion[1]))
    return steps


def _stage(name: str, poses: np.ndarray, q: Queries, opts: LocalizeOptions) -> dict[str, Any]:
    out: dict[str, Any] = {"stage": name}
    if q.truth is not None:
        out.update(localization_metrics(poses, q.truth, RECALL_M, opts.correct_m))
    return out


def _tum(path: Path, timestamps: np.ndarray, poses: np.ndarray) -> None:
    """TUM trajectory lines `t x y z qx qy qz qw` (seconds), as evo reads them."""
    half = poses[:, 2] / 2.0
    rows = np.column_stack(
        [poses[:, 0], poses[:, 1], np.zeros((len(poses), 3)), np.sin(half), np.cos(half)]
    )
    lines = (
        f"{t // 1_000_000}.{t % 1_000_000:06d} " + " ".join(f"{v:.6f}" for v in r) + "\n"
        for t, r in zip(np.asarray(timestamps, np.int64).tolist(), rows, strict=True)
    )
    write_text_atomic(path, "".join(lines))


@locks_output
def run_localization(
    query_dir: Path,
    out: Path,
    cfg: Radar2LidarConfig,
    opts: LocalizeOptions,
    *,
    map_yaml: Path | None = None,
    route: Path | None = None,
    database: Path | None = None,
    route_frames: int | None = None,
    checkpoint: Path | None = None,
    gps: Path | None = None,
    rerun: Path | None = None,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Localise every scan of `query_dir`; writes OUT/poses.csv, poses.tum (and truth.tum),
    summary.json and figures (and the Rerun recording `rerun`), and returns the summary."""
    if (database is None) == (route is None):
        raise ValueError("give either a prepared database, or a map and a route")
    if route is not None and map_yaml is None:
        raise ValueError("a route needs its map (--map)")
    if opts.method not in LOCALIZE_METHODS:
        raise ValueError(f"unknown method {opts.method!r}; choose from {LOCALIZE_METHODS}")
    if rerun is not None:  # before any work
        from radar2lidar.plotting.rerun_recording import require_rerun

        require_rerun(Path(rerun))
    query_dir, out = Path(query_dir), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    timer = StageTimer(4 + (route is not None), log)  # map: simulate + prepare
    seq = open_sequence(query_dir)  # bad queries fail before any rendering
    if len(seq) == 0:
        raise DatasetError(query_dir, "holds no radar scans")
    embedder = None
    if opts.method == "joint":
        from radar2lidar.inference.embedder import load_embedder
        from radar2lidar.inference.pretrained import joint_run

        embedder = load_embedder(joint_run(checkpoint, log=log))
        if embedder.shape != (cfg.representation.rings, cfg.representation.sectors):
            raise DatasetError(
                Path(checkpoint or "the shipped model"),
                f"takes {embedder.shape} polar images, the settings give "
                f"{(cfg.representation.rings, cfg.representation.sectors)}",
            )
    if database is not None:
        db = timer(
            "database",
            lambda: dbs.from_prepared(database, map_yaml, out, cfg.representation, log, progress),
        )
    else:  # its simulate and prepare stages report to the timer themselves
        db = dbs.from_map(map_yaml, route, out, cfg, timer, route_frames, progress)
    t0 = time.perf_counter()
    # the GPS fit needs the whole route: its track covers the drive, not the database's stretch
    truth_from = (gps, db.prepared.poses if route is None else load_pose_file(route))
    refine = opts.refine and db.occupancy is not None
    q = timer("read queries", lambda: read_queries(seq, db, truth_from, opts, progress, refine))

    def place() -> tuple[PlaceSearch, np.ndarray, np.ndarray]:
        search = PlaceSearch(db, opts, embedder, out, cfg.evaluation)  # built once
        return search, *search.distances(q.images)  # batched: 1.7x faster a scan

    search, dist, features = timer("place", place)
    single = np.argmin(dist, axis=1)
    stages = [
        _stage("place and yaw", poses_at(db, single, search.shifts(features, single)), q, opts)
    ]
    try:
        steps, odometry = step_lengths(q.seq.poses), "the query's poses"
    except DatasetError:
        if q.detections is None:
            q.detections = read_detections(seq, opts, db.prepared.config.max_range, progress)
        steps, odometry = registered_steps(q.detections), "scan-to-scan registration"
    # every later stage is the Localizer's, scan by scan, as a robot runs it (imported here:
    # it imports this module)
    from radar2lidar.pipelines.localizer import Localizer

    loc = Localizer(db, search, opts, q.seq.radar_mount)
    points = q.detections or [None] * len(q.images)
    found = timer(
        "sequence, refinement and acceptance, scan by scan",
        lambda: [
            loc.localize_searched(dist[i : i + 1], features[i : i + 1], points[i], steps[i])
            for i in tqdm(range(len(q.images)), desc="scans", disable=not progress, leave=False)
        ],
    )
    chosen = np.array([p.place for p in found])
    if opts.sequence > 1:
        poses = poses_at(db, chosen, search.shifts(features, chosen))
        stages.append(_stage(f"sequence {opts.sequence}", poses, q, opts))
    poses = np.array([[p.x, p.y, p.yaw] for p in found])
    score = np.array([p.score for p in found])
    fitness = np.array([np.nan if p.fitness is None else p.fitness for p in found])
    refine_s = loc.refine_s
    place_s = time.perf_counter() - t0 - refine_s
    if refine:
        stages.append(_stage("metric refinement", poses, q, opts))
    threshold = loc.threshold
    accepted = np.array([p.accepted for p in found])
    summary = _write_outputs(out, q, db, poses, chosen, (score, fitness), accepted, stages, opts)
    summary.update(
        {
            "query": str(query_dir),
            "database": str(db.path),
            "map": None if db.occupancy is None else str(db.occupancy.path),
            "method": opts.method,
            "candidates": search.k if opts.method == "joint" else None,
            "options": asdict(opts),
            "accept_threshold": threshold,
            "odometry": odometry,
            "truth": q.truth_source,
            "refined": refine,
            "speed_scans_per_s": {
                "place_yaw_sequence": len(q.images) / max(place_s, 1e-9),
                "refinement": len(q.images) / refine_s if refine_s else None,
            },
            "timings_s": timer.timings,
        }
    )
    if q.truth is not None and opts.sequence > 1:
        summary["recall_by_sequence"] = _recall_by_sequence(q, db, dist, steps, opts)
    summary["figures"] = _figures(out, q, db, poses, accepted, summary, opts)
    if rerun is not None:
        from radar2lidar.plotting.rerun_recording import write_recording

        if q.detections is None:
            q.detections = read_detections(seq, opts, db.prepared.config.max_range, progress)
        stamps = np.asarray(q.seq.timestamps, np.int64)
        write_recording(
            Path(rerun), db, poses, accepted, score, chosen, q.truth, stamps, q.images,
            q.detections,
        )  # fmt: skip
        summary["rerun"] = str(rerun)
    write_json_atomic(out / "summary.json", summary)
    return summary


def _recall_by_sequence(q, db, dist, steps, opts) -> dict[str, dict[str, float]]:
    """Place recall for every window 1..N (before refinement): what fusing more scans buys."""
    out = {}
    for n in range(1, opts.sequence + 1):
        chosen = sequence_filter(dist, steps, db.prepared.poses, n)[0]
        err = np.hypot(*(db.prepared.poses[chosen, :2] - q.truth[:, :2]).T)
        out[str(n)] = {f"{d:g}": float(np.mean(err <= d)) for d in RECALL_M}
    return out


def _write_outputs(out, q, db, poses, chosen, scores, accepted, stages, opts) -> dict[str, Any]:
    score, fitness = scores
    stamps = np.asarray(q.seq.timestamps, np.int64)
    rows = [
        {
            "timestamp": int(stamps[i]),
            "x": f"{poses[i, 0]:.3f}",
            "y": f"{poses[i, 1]:.3f}",
            "yaw": f"{poses[i, 2]:.5f}",
            "score": f"{score[i]:.4f}",
            "fitness": "" if np.isnan(fitness[i]) else f"{fitness[i]:.3f}",
            "database_index": int(chosen[i]),
            "accepted": int(accepted[i]),
        }
        for i in range(len(poses))
    ]
    write_csv_atomic(out / "poses.csv", rows)
    _tum(out / "poses.tum", stamps, poses)
    summary: dict[str, Any] = {
        "scans": len(poses),
        "accepted": int(accepted.sum()),
        "stages": stages,
    }
    if q.truth is not None:
        _tum(out / "truth.tum", stamps, q.truth)
        err = pose_errors(poses, q.truth)[0]
        pr = accepted_pr(score, err, opts.correct_m)
        ok = err <= opts.correct_m
        summary["accepted_precision"] = float(ok[accepted].mean()) if accepted.any() else None
        summary["accepted_recall"] = float((ok & accepted).mean())
        summary["pr"] = pr.summary()
    return summary


def _figures(out, q, db, poses, accepted, summary, opts) -> list[str]:
    from radar2lidar.plotting.localization import plot_accepted_pr, plot_localization, plot_recall

    i = opts.figure_scan if opts.figure_scan is not None else len(poses) // 2
    i = int(np.clip(i, 0, len(poses) - 1))
    if q.detections is not None:
        points = q.detections[i]
    else:
        scan, cfg = q.seq.radar(i), db.prepared.config
        points = detect(scan, q.seq.radar_mount, opts.detector, opts.per_azimuth, cfg.max_range)
    figs = [plot_localization(out / "localization.png", db, poses, accepted, q.truth, i, points)]
    if "pr" in summary:
        figs.append(plot_accepted_pr(out / "accepted_pr.png", summary["pr"], opts.correct_m))
    if "recall_by_sequence" in summary:
        figs.append(plot_recall(out / "recall_by_sequence.png", summary["recall_by_sequence"]))
    return [f.name for f in figs]
