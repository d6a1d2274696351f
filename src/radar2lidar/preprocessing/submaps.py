"""Lidar submaps around each radar frame (paper Sec. 3.1, Algorithm 1), at a cost linear in length.

A single lidar scan is too sparse to compare with a 360-degree radar sweep, so each radar frame
gets a submap accumulated from the lidar scans driven around it:

1. Keyframes: a forward pass keeps a lidar scan only once the vehicle has moved at least
   `submap_min_motion` (0.2 m) since the last kept one, so standing still adds nothing.
2. Window (Algorithm 1): from the radar frame's pose p_t the window grows greedily backwards and
   forwards over the keyframes while each keyframe's planar distance from p_t stays
   <= `submap_max_distance` and its wrapped yaw difference stays <= `submap_max_yaw_deg`; the
   first keyframe that breaks either test stops that side. Windows are found for all frames at
   once with vectorised blocks of candidates, so the cost is frames x window length.
3. Height band: the radar is a 2-D sensor whose beam has only a few degrees of elevation, so the
   lidar points that can match a radar return are those near the radar's own plane. The default
   band (-1.5 m, +3.0 m) relative to the radar plane (radar_mount.z) drops the road surface (about
   2 m below a roof-mounted radar on MulRan and Oxford) and overhead clutter (tree canopies,
   bridges, signs) while keeping kerbs, cars, walls and trunks.
4. Voxels: each keyframe is voxelised once, in its own frame, to `voxel_size` (centroids), and its
   voxels are keyed once on a world-aligned grid of the same size. A submap is the de-duplicated
   union of the world voxels of its window's keyframes (voxel centres), expressed in the radar's
   frame at t (radar_mount applied), so it is centred where the radar image is. Every window
   reuses the cached per-keyframe voxels; nothing raw is re-transformed per window.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from radar2lidar.config import RepresentationConfig
from radar2lidar.datasets.base import Sequence
from radar2lidar.errors import DatasetError
from radar2lidar.geometry import compose, wrap_angle

_BLOCK = 64  # candidates tested per vectorised step of the window search


def select_keyframes(lidar_poses: np.ndarray, min_motion: float) -> np.ndarray:
    """int64 indices of the lidar scans kept by the motion skip (the first scan is always kept)."""
    n = len(lidar_poses)
    if n == 0 or min_motion <= 0:
        return np.arange(n, dtype=np.int64)
    xs, ys = lidar_poses[:, 0].tolist(), lidar_poses[:, 1].tolist()
    kept = [0]
    lx, ly = xs[0], ys[0]
    for k in range(1, n):
        if math.hypot(xs[k] - lx, ys[k] - ly) >= min_motion:
            kept.append(k)
            lx, ly = xs[k], ys[k]
    return np.asarray(kept, dtype=np.int64)


def _within(frame_poses: np.ndarray, key_poses: np.ndarray, r_max: float, yaw_max: float):
    """Algorithm 1's test, broadcast over (frames, candidates)."""
    d = np.hypot(key_poses[..., 0] - frame_poses[..., 0], key_poses[..., 1] - frame_poses[..., 1])
    dyaw = np.abs(wrap_angle(key_poses[..., 2] - frame_poses[..., 2]))
    return (d <= r_max) & (dyaw <= yaw_max)


def _extend(
    start: np.ndarray,
    step: int,
    frame_poses: np.ndarray,
    key_poses: np.ndarray,
    r_max: float,
    yaw_max: float,
) -> np.ndarray:
    """Number of consecutive keyframes accepted from `start` going in direction `step`."""
    n_keys = len(key_poses)
    first = start if step > 0 else start - 1
    accepted = np.zeros(len(start), dtype=np.int64)
    pending = np.arange(len(start))
    offsets = np.arange(_BLOCK)
    while pending.size:
        k = first[pending, None] + step * (accepted[pending, None] + offsets)
        inside = (k >= 0) & (k < n_keys)
        cand = key_poses[np.clip(k, 0, max(n_keys - 1, 0))] if n_keys else np.zeros(k.shape + (3,))
        ok = inside & _within(frame_poses[pending, None, :], cand, r_max, yaw_max)
        fails = ~ok
        stopped = fails.any(axis=1)
        accepted[pending] += np.where(stopped, fails.argmax(axis=1), _BLOCK)
        pending = pending[~stopped]
    return accepted


def submap_windows(
    frame_times: np.ndarray,
    frame_poses: np.ndarray,
    key_times: np.ndarray,
    key_poses: np.ndarray,
    max_distance: float,
    max_yaw: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Algorithm 1 windows: keyframes [lo[i], hi[i]) around each frame (empty when lo == hi).

    Keyframes at or before the frame's time are candidates backwards, later ones forwards;
    `max_yaw` is in radians and compared with the wrapped yaw difference.
    """
    frame_poses = np.asarray(frame_poses, np.float64)
    key_poses = np.asarray(key_poses, np.float64)
    split = np.searchsorted(key_times, frame_times, side="right").astype(np.int64)
    back = _extend(split, -1, frame_poses, key_poses, max_distance, max_yaw)
    fwd = _extend(split, +1, frame_poses, key_poses, max_distance, max_yaw)
    return split - back, split + fwd


@dataclass(frozen=True)
class SubmapPlan:
    """Which keyframes each radar frame's submap uses; cheap, computed for the whole sequence."""

    keyframes: np.ndarray  # int64 [Kk] lidar scan indices
    lo: np.ndarray  # int64 [N] first keyframe (index into `keyframes`) of each frame's window
    hi: np.ndarray  # int64 [N] one past the last

    def window_size(self, i: int) -> int:
        return int(self.hi[i] - self.lo[i])


def plan_submaps(seq: Sequence, cfg: RepresentationConfig) -> SubmapPlan:
    """Keyframes and Algorithm 1 windows of every radar frame of `seq`."""
    lt = np.asarray(seq.lidar_timestamps, np.int64)
    lp = np.asarray(seq.lidar_poses, np.float64)
    if len(lt) == 0:
        raise DatasetError(seq.root, "has no lidar scans, and lidar submaps need them")
    if lp.shape != (len(lt), 3):
        raise DatasetError(
            seq.root, f"lidar poses have shape {lp.shape} but there are {len(lt)} lidar scans"
        )
    if np.any(np.diff(lt) < 0):
        raise DatasetError(seq.root, "lidar timestamps are not in increasing order")
    keys = select_keyframes(lp, cfg.submap_min_motion)
    lo, hi = submap_windows(
        np.asarray(seq.timestamps, np.int64),
        np.asarray(seq.poses, np.float64),
        lt[keys],
        lp[keys],
        cfg.submap_max_distance,
        np.deg2rad(cfg.submap_max_yaw_deg),
    )
    return SubmapPlan(keys, lo, hi)


def voxelise(points: np.ndarray, voxel: float) -> np.ndarray:
    """Centroids (float64 [V, 3]) of the points of (M, 3+) `points` in each occupied voxel."""
    p = np.asarray(points[:, :3], np.float64)
    if len(p) == 0:
        return np.zeros((0, 3))
    k = np.floor(p / voxel).astype(np.int64) + (1 << 20)
    if k.min() < 0 or k.max() >= (1 << 21):
        raise ValueError("lidar points further than 500 km from the sensor")
    packed = (k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2]
    _, inv, counts = np.unique(packed, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    out = np.stack([np.bincount(inv, weights=p[:, j]) for j in range(3)], axis=1)
    return out / counts[:, None]


def radar_pose(seq: Sequence, i: int) -> np.ndarray:
    """World (x, y, yaw) of the radar at frame i: the vehicle pose composed with radar_mount."""
    m = seq.radar_mount
    return compose(np.asarray(seq.poses[i], np.float64), np.array([m.x, m.y, m.yaw]))


class SubmapAccumulator:
    """Submaps for a block of radar frames, loading and voxelising each keyframe exactly once.

    The union of the window's voxels is kept as a reference count per world voxel, and the
    window slides from frame to frame: a new frame only adds and removes the keyframes that
    differ from the previous window, instead of re-merging the whole window.
    """

    def __init__(
        self,
        seq: Sequence,
        cfg: RepresentationConfig,
        plan: SubmapPlan,
        frames,
        key_cache: dict[int, np.ndarray] | None = None,
    ):
        """`key_cache` (keyframe -> world voxel keys) carries the keyframes shared with the
        previous block, so consecutive blocks do not voxelise their overlap twice; it is
        updated in place to hold exactly this block's keyframes."""
        self.seq, self.cfg, self.plan = seq, cfg, plan
        frames = np.asarray(frames, np.int64)
        lo, hi = plan.lo[frames], plan.hi[frames]
        has = hi > lo
        self._base = 0
        self._pos = np.zeros(0, np.int64)
        self._offsets = np.zeros(1, np.int64)
        self._ids = np.zeros(0, np.int64)
        self._centres_xy = np.zeros((0, 2))
        self._centres_z = np.zeros(0, np.float32)
        self._count = np.zeros(0, np.int32)
        self._window = (0, 0)
        if not has.any():
            return
        base, top = int(lo[has].min()), int(hi[has].max())
        cover = np.zeros(top - base + 1, np.int64)
        np.add.at(cover, lo[has] - base, 1)
        np.add.at(cover, hi[has] - base, -1)
        needed = np.flatnonzero(np.cumsum(cover)[:-1] > 0) + base
        self._pos = np.full(top - base, -1, np.int64)
        self._pos[needed - base] = np.arange(len(needed))
        self._base = base
        cache = {} if key_cache is None else key_cache
        keys = [cache[int(k)] if int(k) in cache else self._scan_keys(int(k)) for k in needed]
        cache.clear()
        cache.update(zip(needed.tolist(), keys, strict=True))
        self._index_voxels(keys)

    def _scan_keys(self, key_index: int) -> np.ndarray:
        """World voxel keys (int64 [V, 3]) of one keyframe, after the height band."""
        seq, cfg = self.seq, self.cfg
        k = int(self.plan.keyframes[key_index])
        pts = np.asarray(seq.lidar_scan(k))
        if pts.ndim != 2 or pts.shape[1] < 3:
            raise DatasetError(seq.root, f"lidar scan {k} has shape {pts.shape}, expected (M, 4)")
        z = pts[:, 2].astype(np.float64) - seq.radar_mount.z
        band = (z >= cfg.height_band[0]) & (z <= cfg.height_band[1])
        keep = band & np.isfinite(pts[:, :3]).all(axis=1)
        local = np.column_stack([pts[keep, 0], pts[keep, 1], z[keep]])
        cent = voxelise(local, cfg.voxel_size)
        pose = np.asarray(seq.lidar_poses[k], np.float64)
        c, s = np.cos(pose[2]), np.sin(pose[2])
        world = np.column_stack(
            [
                pose[0] + c * cent[:, 0] - s * cent[:, 1],
                pose[1] + s * cent[:, 0] + c * cent[:, 1],
                cent[:, 2],
            ]
        )
        return np.floor(world / cfg.voxel_size).astype(np.int64)

    def _index_voxels(self, keys: list[np.ndarray]) -> None:
        """Dense ids (unique within each keyframe) and centres for every world voxel."""
        sizes = [len(k) for k in keys]
        if sum(sizes) == 0:
            self._offsets = np.zeros(len(keys) + 1, np.int64)
            return
        allkeys = np.concatenate(keys)
        origin = allkeys.min(axis=0)
        rel = allkeys - origin
        if rel[:, 0].max() >= 1 << 24 or rel[:, 1].max() >= 1 << 24 or rel[:, 2].max() >= 1 << 15:
            raise DatasetError(self.seq.root, "lidar submap spans thousands of kilometres")
        packed = (rel[:, 0] << 39) | (rel[:, 1] << 15) | rel[:, 2]
        uniq, inv = np.unique(packed, return_inverse=True)
        bounds = np.concatenate([[0], np.cumsum(sizes)])
        per_key = [np.unique(inv[a:b]) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        self._ids = np.concatenate(per_key).astype(np.int64)
        self._offsets = np.concatenate([[0], np.cumsum([len(k) for k in per_key])]).astype(np.int64)
        ukeys = np.stack(
            [uniq >> 39, (uniq >> 15) & ((1 << 24) - 1), uniq & ((1 << 15) - 1)], axis=1
        )
        centres = (ukeys + origin + 0.5) * self.cfg.voxel_size
        self._centres_xy = centres[:, :2]
        self._centres_z = centres[:, 2].astype(np.float32)
        self._count = np.zeros(len(uniq), np.int32)

    def _apply(self, first: int, last: int, delta: int) -> None:
        """Add (delta=1) or remove (delta=-1) keyframes [first, last) from the running union."""
        for kk in range(first, last):
            p = self._pos[kk - self._base] if 0 <= kk - self._base < len(self._pos) else -1
            if p < 0:
                raise ValueError(f"keyframe {kk} was not loaded by this accumulator's block")
            self._count[self._ids[self._offsets[p] : self._offsets[p + 1]]] += delta

    def _slide(self, lo: int, hi: int) -> None:
        plo, phi = self._window
        if phi <= plo:
            plo = phi = lo
        self._apply(plo, min(phi, lo), -1)
        self._apply(max(plo, hi), phi, -1)
        self._apply(lo, min(hi, plo), +1)
        self._apply(max(lo, phi), hi, +1)
        self._window = (lo, hi)

    def submap(self, i: int) -> np.ndarray:
        """float32 [P, 3] voxel centres of frame i's submap in its radar frame (z: above radar)."""
        lo, hi = int(self.plan.lo[i]), int(self.plan.hi[i])
        if hi <= lo:
            return np.zeros((0, 3), np.float32)
        self._slide(lo, hi)
        members = np.flatnonzero(self._count > 0)
        rp = radar_pose(self.seq, i)
        c, s = np.cos(rp[2]), np.sin(rp[2])
        dx = self._centres_xy[members, 0] - rp[0]
        dy = self._centres_xy[members, 1] - rp[1]
        out = np.empty((len(members), 3), np.float32)
        out[:, 0] = c * dx + s * dy
        out[:, 1] = -s * dx + c * dy
        out[:, 2] = self._centres_z[members]
        return out
