"""SE(2) poses as (x, y, yaw) arrays: the one planar convention every module shares.

World and vehicle frames are x forward, y left, z up; yaw is counter-clockwise from +x, radians.
"""

from __future__ import annotations

import numpy as np


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def se2_matrix(pose: np.ndarray) -> np.ndarray:
    """(..., 3) poses -> (..., 3, 3) homogeneous matrices mapping vehicle to world coordinates."""
    pose = np.asarray(pose, dtype=np.float64)
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    m = np.zeros(pose.shape[:-1] + (3, 3))
    m[..., 0, 0], m[..., 0, 1], m[..., 0, 2] = c, -s, pose[..., 0]
    m[..., 1, 0], m[..., 1, 1], m[..., 1, 2] = s, c, pose[..., 1]
    m[..., 2, 2] = 1.0
    return m


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a ⊕ b: the pose b, given in frame a, expressed in a's parent frame."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def inverse(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -c * a[..., 0] - s * a[..., 1]
    y = s * a[..., 0] - c * a[..., 1]
    return np.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)


def relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The pose of b seen from a: inverse(a) ⊕ b."""
    return compose(inverse(a), b)


def transform_points(pose: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Map (N, 2+) points from frame `pose` into its parent frame; extra columns pass through."""
    xy = np.asarray(xy)
    c, s = np.cos(pose[2]), np.sin(pose[2])
    out = np.array(xy, dtype=np.result_type(xy.dtype, np.float32), copy=True)
    out[:, 0] = pose[0] + c * xy[:, 0] - s * xy[:, 1]
    out[:, 1] = pose[1] + s * xy[:, 0] + c * xy[:, 1]
    return out


def accumulate(relative_motions: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
    """Chain (N, 3) relative motions into N+1 absolute poses, starting at `start` (origin)."""
    rel = np.asarray(relative_motions, np.float64).reshape(-1, 3)
    start = np.zeros(3) if start is None else np.asarray(start, np.float64)
    yaw = start[2] + np.concatenate([[0.0], np.cumsum(rel[:, 2])])
    c, s = np.cos(yaw[:-1]), np.sin(yaw[:-1])
    step = np.stack([c * rel[:, 0] - s * rel[:, 1], s * rel[:, 0] + c * rel[:, 1]], axis=-1)
    xy = start[:2] + np.concatenate([np.zeros((1, 2)), np.cumsum(step, axis=0)])
    return np.column_stack([xy, wrap_angle(yaw)])


def interpolate_poses(times: np.ndarray, poses: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Linearly interpolate (x, y) and the unwrapped yaw of timed poses at `query` times.

    Queries outside [times[0], times[-1]] are clamped to the ends; callers that must not
    extrapolate check the range first.
    """
    times = np.asarray(times, np.float64)
    query = np.asarray(query, np.float64)
    yaw = np.unwrap(poses[:, 2])
    out = np.stack(
        [
            np.interp(query, times, poses[:, 0]),
            np.interp(query, times, poses[:, 1]),
            wrap_angle(np.interp(query, times, yaw)),
        ],
        axis=-1,
    )
    return out


def distance_along(poses: np.ndarray) -> np.ndarray:
    """Planar distance driven from the first pose to each pose, metres (starts at 0)."""
    steps = np.linalg.norm(np.diff(np.asarray(poses)[:, :2], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def path_length(poses: np.ndarray) -> float:
    """Driven planar distance along a pose sequence, metres."""
    return float(distance_along(poses)[-1]) if len(poses) else 0.0


def fit_rigid_2d(
    source: np.ndarray, target: np.ndarray, weights: np.ndarray | None = None
) -> np.ndarray:
    """The rotation and translation (no scale, no reflection) that best map `source` points
    onto corresponding `target` points in the least-squares sense, as a pose (x, y, yaw):
    target ≈ transform_points(pose, source). Closed form (2-D Kabsch)."""
    src, dst = np.asarray(source, np.float64)[:, :2], np.asarray(target, np.float64)[:, :2]
    if len(src) != len(dst) or len(src) < 2:
        raise ValueError(f"need two or more corresponding points, got {len(src)} and {len(dst)}")
    w = np.ones(len(src)) if weights is None else np.asarray(weights, np.float64)
    w = w / w.sum()
    mu_s, mu_d = w @ src, w @ dst
    a, b = src - mu_s, dst - mu_d
    # the angle maximising sum w (b . R a): atan2 of the summed cross and dot products
    yaw = np.arctan2(w @ (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), w @ (a * b).sum(1))
    c, s = np.cos(yaw), np.sin(yaw)
    t = mu_d - np.array([c * mu_s[0] - s * mu_s[1], s * mu_s[0] + c * mu_s[1]])
    return np.array([t[0], t[1], float(wrap_angle(yaw))])
