"""Place a drive in a map's frame by its trajectory alone: a GPS/INS track (UTM, say) against a
reference trajectory of the same route in the map's own frame (a previous drive's poses).

The two drives were not driven at the same time, so there are no timed correspondences: the fit
is a trimmed point-to-point ICP over the route's geometry. ICP only finds the nearest optimum,
so it starts from many placements: the track's start on every 10 m of the reference, heading
along (or against) the reference there, plus a few offsets. The coarse score of every start is
computed at once; the best `starts` are settled by ICP on the track's first 300 m, every
distinct fit among them is scored on the whole track, and the best few are refined there.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree

from radar2lidar.geometry import distance_along, fit_rigid_2d, transform_points, wrap_angle


@dataclass(frozen=True)
class TrackAlignment:
    transform: np.ndarray  # (x, y, yaw): map_xy = transform_points(transform, track_xy)
    median_residual_m: float  # distance from each fitted track point to the reference route
    p90_residual_m: float
    inlier_share: float  # track points within the trimming distance of the route
    points: int  # track points used

    def summary(self) -> dict:
        out = asdict(self)
        out["transform"] = {
            "x": float(self.transform[0]),
            "y": float(self.transform[1]),
            "yaw": float(self.transform[2]),
        }
        return out


def resample_by_distance(xy: np.ndarray, step: float) -> np.ndarray:
    """Indices of `xy` at least `step` metres apart along the path (stops add no points)."""
    along = distance_along(np.asarray(xy, np.float64))
    marks = np.searchsorted(along, np.arange(0.0, along[-1] + 1e-9, step))
    return np.unique(np.minimum(marks, len(xy) - 1))


def _densify(xy: np.ndarray, step: float) -> np.ndarray:
    """Points every `step` metres along a polyline, so point-to-point ICP does not snap to the
    reference's own sample spacing."""
    along = distance_along(xy)
    keep = np.concatenate([[True], np.diff(along) > 0])
    xy, along = xy[keep], along[keep]
    s = np.arange(0.0, along[-1], step)
    return np.column_stack([np.interp(s, along, xy[:, 0]), np.interp(s, along, xy[:, 1])])


def _headings(xy: np.ndarray, lookahead: float) -> np.ndarray:
    """Direction of travel at each point, over the next `lookahead` metres."""
    along = distance_along(xy)
    ahead = np.minimum(np.searchsorted(along, along + lookahead), len(xy) - 1)
    d = xy[ahead] - xy
    back = ahead == np.arange(len(xy))  # the last points look backwards instead
    d[back] = xy[back] - xy[np.maximum(np.searchsorted(along, along[back] - lookahead), 0)]
    return np.arctan2(d[:, 1], d[:, 0])


def _icp(
    track: np.ndarray, tree: cKDTree, route: np.ndarray, pose: np.ndarray, trim: float, iters: int
) -> tuple[np.ndarray, np.ndarray]:
    """Trimmed ICP from `pose`; returns the pose and the final residuals."""
    for _ in range(iters):
        dist, idx = tree.query(transform_points(pose, track))
        cut = max(trim, 3.0 * float(np.median(dist)))  # loose while far, `trim` once close
        inl = dist <= cut
        if inl.sum() < 3:
            break
        new = fit_rigid_2d(track[inl], route[idx[inl]])
        done = np.hypot(*(new[:2] - pose[:2])) < 1e-4 and abs(wrap_angle(new[2] - pose[2])) < 1e-6
        pose = new
        if done:
            break
    return pose, tree.query(transform_points(pose, track))[0]


def _coarse_starts(
    head: np.ndarray, route: np.ndarray, tree: cKDTree, offsets_deg: tuple[float, ...], count: int
) -> np.ndarray:
    """The `count` best of all placements [count, 3] that put the track's first point on a
    10 m anchor of the route, heading along or against it (plus offsets), scored at once by the
    median distance of the track's head to the route."""
    anchors = route[resample_by_distance(route, 10.0)]
    turn = np.array([0.0, np.pi])[None, :, None] + np.deg2rad(np.asarray(offsets_deg))
    yaw = (_headings(anchors, 30.0)[:, None, None] + turn - _headings(head, 30.0)[0]).ravel()
    start = np.repeat(anchors, turn.size, axis=0)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    tx = start[:, :1] - (c * head[0, 0] - s * head[0, 1])
    ty = start[:, 1:] - (s * head[0, 0] + c * head[0, 1])
    moved = np.stack([tx + c * head[:, 0] - s * head[:, 1], ty + s * head[:, 0] + c * head[:, 1]])
    dist = tree.query(moved.reshape(2, -1).T)[0].reshape(len(yaw), len(head))
    best = np.argsort(np.median(np.minimum(dist, 50.0), axis=1))[:count]
    return np.column_stack([tx[best, 0], ty[best, 0], yaw[best]])


def _distinct(poses: list[np.ndarray], centre: np.ndarray, radius: float = 5.0) -> list[np.ndarray]:
    """Poses in order, dropping any that puts `centre` within `radius` of an earlier one."""
    kept: list[np.ndarray] = []
    for pose in poses:
        at = transform_points(pose, centre[None])[0]
        if all(np.hypot(*(at - transform_points(k, centre[None])[0])) > radius for k in kept):
            kept.append(pose)
    return kept


def align_track(
    track_xy: np.ndarray,
    reference_xy: np.ndarray,
    *,
    max_length: float | None = 3000.0,
    step: float = 2.0,
    trim: float = 5.0,
    heading_offsets_deg: tuple[float, ...] = (-20.0, -10.0, 0.0, 10.0, 20.0),
    starts: int = 64,
) -> TrackAlignment:
    """Fit the rigid transform taking `track_xy` (any planar metric frame, e.g. (north, -east)
    of UTM, which is right-handed like the map) onto the route of `reference_xy`.

    Only the first `max_length` metres of the track are used (None: all): along-track errors
    grow where the drives diverge. `trim` is the distance (m) beyond which a track point counts
    as off the route and is left out of the fit.
    """
    track = np.asarray(track_xy, np.float64)[:, :2]
    ref = np.asarray(reference_xy, np.float64)[:, :2]
    if len(track) < 3 or len(ref) < 2:
        raise ValueError("the track needs 3+ points and the reference 2+")
    track = track[resample_by_distance(track, step)]
    if max_length is not None:
        track = track[: max(3, int(np.searchsorted(distance_along(track), max_length)))]
    if len(track) < 3:
        raise ValueError("the track does not move: nothing to align")
    route = _densify(ref, min(step, 0.5))
    tree = cKDTree(route)

    def fit(points: np.ndarray, pose: np.ndarray, iters: int):
        pose, res = _icp(points, tree, route, pose, trim, iters)
        return float(np.mean(np.minimum(res, trim))), pose, res

    head = track[: max(3, int(np.searchsorted(distance_along(track), 300.0)))]
    settled = sorted(
        (fit(head, p, 15) for p in _coarse_starts(head, route, tree, heading_offsets_deg, starts)),
        key=lambda item: item[0],
    )
    candidates = _distinct([pose for _, pose, _ in settled], track.mean(axis=0))
    # every distinct fit a few iterations on the whole track; the best few to convergence
    rough = sorted((fit(track, p, 25) for p in candidates), key=lambda item: item[0])
    _, pose, res = min((fit(track, p, 50) for _, p, _ in rough[:3]), key=lambda item: item[0])
    return TrackAlignment(
        transform=np.array([pose[0], pose[1], float(wrap_angle(pose[2]))]),
        median_residual_m=float(np.median(res)),
        p90_residual_m=float(np.percentile(res, 90)),
        inlier_share=float(np.mean(res <= trim)),
        points=len(track),
    )


def poses_along_track(
    times_us: np.ndarray, track_t: np.ndarray, track_xy: np.ndarray, lookahead_s: float = 0.5
) -> np.ndarray:
    """(x, y, yaw) at `times_us` from a timed track already in the target frame: position by
    linear interpolation, heading from the motion over ±`lookahead_s` (a GPS fix has none).
    Times outside the track raise ValueError: a pose there would be a guess."""
    t = np.asarray(times_us, np.int64)
    tt = np.asarray(track_t, np.int64)
    if len(t) and (t.min() < tt[0] or t.max() > tt[-1]):
        raise ValueError(
            f"times {t.min()}..{t.max()} us fall outside the track ({tt[0]}..{tt[-1]})"
        )
    dt = int(lookahead_s * 1e6)

    def at(q: np.ndarray) -> np.ndarray:
        q = np.clip(q, tt[0], tt[-1]).astype(np.float64)
        ref = tt.astype(np.float64)
        return np.column_stack(
            [np.interp(q, ref, track_xy[:, 0]), np.interp(q, ref, track_xy[:, 1])]
        )

    ahead, behind = at(t + dt), at(t - dt)
    d = ahead - behind
    return np.column_stack([at(t), np.arctan2(d[:, 1], d[:, 0])])
