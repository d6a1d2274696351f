"""Algorithm 1 windows, the motion skip and submap accumulation against brute-force references."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from preprocessing_util import PoseSequence, SyntheticSequence

from radar2lidar.config import RepresentationConfig
from radar2lidar.datasets.base import Mount
from radar2lidar.errors import DatasetError
from radar2lidar.geometry import compose, inverse, wrap_angle
from radar2lidar.preprocessing.submaps import (
    SubmapAccumulator,
    plan_submaps,
    select_keyframes,
    submap_windows,
    voxelise,
)


def ref_keyframes(poses: np.ndarray, min_motion: float) -> list[int]:
    kept: list[int] = []
    for k in range(len(poses)):
        if not kept or np.hypot(*(poses[k, :2] - poses[kept[-1], :2])) >= min_motion:
            kept.append(k)
    return kept


def ref_windows(ft, fp, kt, kp, r_max, yaw_max):
    """Literal Algorithm 1: walk outwards one keyframe at a time until a test fails."""

    def ok(i: int, k: int) -> bool:
        d = np.hypot(kp[k, 0] - fp[i, 0], kp[k, 1] - fp[i, 1])
        return bool(d <= r_max and abs(wrap_angle(kp[k, 2] - fp[i, 2])) <= yaw_max)

    out = []
    for i in range(len(ft)):
        split = sum(1 for t in kt if t <= ft[i])
        lo = split
        while lo - 1 >= 0 and ok(i, lo - 1):
            lo -= 1
        hi = split
        while hi < len(kt) and ok(i, hi):
            hi += 1
        out.append((lo, hi))
    return out


@st.composite
def trajectories(draw):
    n = draw(st.integers(1, 60))
    step = draw(
        st.lists(st.sampled_from([0.0, 0.05, 0.15, 0.3, 1.0, 5.0, 20.0]), min_size=n, max_size=n)
    )
    turn = draw(st.lists(st.floats(-1.2, 1.2), min_size=n, max_size=n))
    yaw0 = draw(st.sampled_from([0.0, np.pi - 0.05, -np.pi + 0.05, 3.0]))
    yaw = yaw0 + np.cumsum(turn)
    xy = np.cumsum(np.column_stack([np.cos(yaw), np.sin(yaw)]) * np.asarray(step)[:, None], 0)
    lidar_poses = np.column_stack([xy, wrap_angle(yaw)])
    lidar_t = np.cumsum(draw(st.lists(st.integers(1, 5), min_size=n, max_size=n))) * 100_000
    m = draw(st.integers(1, 20))
    idx = draw(st.lists(st.integers(0, n - 1), min_size=m, max_size=m))
    shift = draw(st.sampled_from([-50_000, 0, 50_000, 10_000_000, -10_000_000]))
    frame_t = np.sort(lidar_t[idx] + shift)
    frame_p = lidar_poses[np.sort(idx)] + np.array([0.3, -0.2, 0.05])
    frame_p[:, 2] = wrap_angle(frame_p[:, 2])
    return frame_t, frame_p, lidar_t, lidar_poses


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    traj=trajectories(),
    r_max=st.sampled_from([0.5, 5.0, 30.0, 80.0]),
    yaw_deg=st.sampled_from([10.0, 45.0, 90.0, 180.0]),
    min_motion=st.sampled_from([0.0, 0.2, 2.0]),
)
def test_windows_and_keyframes_match_brute_force(traj, r_max, yaw_deg, min_motion):
    ft, fp, lt, lp = traj
    keys = select_keyframes(lp, min_motion)
    assert keys.tolist() == ref_keyframes(lp, min_motion)
    lo, hi = submap_windows(ft, fp, lt[keys], lp[keys], r_max, np.deg2rad(yaw_deg))
    ref = ref_windows(ft, fp, lt[keys], lp[keys], r_max, np.deg2rad(yaw_deg))
    assert list(zip(lo.tolist(), hi.tolist(), strict=True)) == ref


def test_yaw_wrap_keeps_scans_across_pi():
    # Driving straight along yaw ~ pi: lidar yaws alternate between +pi-e and -pi+e.
    yaw = np.where(np.arange(20) % 2 == 0, np.pi - 0.01, -np.pi + 0.01)
    lp = np.column_stack([-np.arange(20.0), np.zeros(20), yaw])
    lt = np.arange(20) * 100_000
    lo, hi = submap_windows(lt[[10]], lp[[10]], lt, lp, 80.0, np.deg2rad(5.0))
    assert (lo[0], hi[0]) == (0, 20)  # without the wrap the 2*pi jump would stop it at once


def test_yaw_limit_and_distance_stop_the_window_greedily():
    # Straight for 10 scans, then a 100-degree turn, then straight again.
    yaw = np.r_[np.zeros(10), np.full(10, np.deg2rad(100))]
    lp = np.column_stack([np.arange(20.0), np.zeros(20), yaw])
    lt = np.arange(20) * 100_000
    lo, hi = submap_windows(lt[[3]], lp[[3]], lt, lp, 80.0, np.deg2rad(90.0))
    assert (lo[0], hi[0]) == (0, 10)
    # Leaves to 100 m and comes back: the return is not in the window (greedy stop).
    x = np.r_[np.arange(0, 101, 10.0), np.arange(90, -1, -10.0)]
    lp = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    lt = np.arange(len(x)) * 100_000
    lo, hi = submap_windows(lt[[0]], lp[[0]], lt, lp, 80.0, np.pi)
    assert (lo[0], hi[0]) == (0, 9)


def test_sequence_start_end_and_frames_outside_lidar_time():
    lp = np.column_stack([np.arange(10.0), np.zeros(10), np.zeros(10)])
    lt = np.arange(10) * 100_000
    ft = np.array([-5_000_000, 0, 900_000, 50_000_000])
    fp = lp[[0, 0, 9, 9]]
    lo, hi = submap_windows(ft, fp, lt, lp, 80.0, np.pi)
    assert lo.tolist() == [0, 0, 0, 0] and hi.tolist() == [10] * 4
    lo, hi = submap_windows(ft, fp, lt, lp, 0.5, np.pi)
    assert list(zip(lo, hi, strict=True)) == [(0, 1), (0, 1), (9, 10), (9, 10)]


def test_motion_skip_collapses_standing_still():
    x = np.r_[np.arange(5.0), np.full(50, 5.0) + np.linspace(0, 0.1, 50), np.arange(6.0, 10.0)]
    lp = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    keys = select_keyframes(lp, 0.2)
    assert len(keys) == 5 + 1 + 4
    assert np.all(np.diff(lp[keys, 0]) >= 0.2)


def test_plan_rejects_missing_or_inconsistent_lidar():
    seq = PoseSequence([0, 1], np.zeros((2, 3)), [], np.zeros((0, 3)))
    with pytest.raises(DatasetError, match="no lidar"):
        plan_submaps(seq, RepresentationConfig())
    seq = PoseSequence([0, 1], np.zeros((2, 3)), [0, 1, 2], np.zeros((2, 3)))
    with pytest.raises(DatasetError, match="lidar poses"):
        plan_submaps(seq, RepresentationConfig())


def test_voxelise_centroids():
    pts = np.array([[0.1, 0.1, 0.1], [0.3, 0.3, 0.3], [0.7, 0.1, 0.1], [-0.1, 0, 0]])
    out = voxelise(pts, 0.5)
    assert sorted(map(tuple, np.round(out, 6))) == [(-0.1, 0, 0), (0.2, 0.2, 0.2), (0.7, 0.1, 0.1)]


def _brute_submap(seq, cfg, plan, i):
    """Raw scans of the window -> band -> per-scan voxels -> world voxel centres -> radar frame."""
    keys = []
    for kk in range(plan.lo[i], plan.hi[i]):
        k = plan.keyframes[kk]
        pts = seq.lidar_scan(k).astype(np.float64)
        z = pts[:, 2] - seq.radar_mount.z
        band = (z >= cfg.height_band[0]) & (z <= cfg.height_band[1])
        cent = voxelise(np.column_stack([pts[band, :2], z[band]]), cfg.voxel_size)
        world = compose(np.broadcast_to(seq.lidar_poses[k], (len(cent), 3)), cent)
        keys.append(np.floor(np.column_stack([world[:, :2], cent[:, 2]]) / cfg.voxel_size))
    centres = (np.unique(np.concatenate(keys), axis=0) + 0.5) * cfg.voxel_size
    m = seq.radar_mount
    rp = compose(seq.poses[i], np.array([m.x, m.y, m.yaw]))
    inv = np.broadcast_to(inverse(rp), (len(centres), 3))
    local = compose(inv, np.column_stack([centres[:, :2], np.zeros(len(centres))]))
    return np.column_stack([local[:, :2], centres[:, 2]])


def _rows(a: np.ndarray) -> np.ndarray:
    a = np.round(np.asarray(a, np.float64), 3)
    return a[np.lexsort(a.T[::-1])]


def test_accumulated_submap_matches_brute_force_and_is_block_independent():
    seq = SyntheticSequence("/tmp/syn-submap", frames=12, walls=60)
    cfg = RepresentationConfig(submap_max_distance=30.0)
    plan = plan_submaps(seq, cfg)
    block = SubmapAccumulator(seq, cfg, plan, np.arange(12))
    for i in (0, 5, 11, 2, 3, 11, 0):  # the window slides both ways and jumps
        got = block.submap(i)
        ref = _brute_submap(seq, cfg, plan, i)
        assert len(got) > 100
        np.testing.assert_allclose(_rows(got), _rows(ref), atol=2e-3)
        alone = SubmapAccumulator(seq, cfg, plan, [i]).submap(i)
        np.testing.assert_array_equal(_rows(alone), _rows(got))


def test_height_band_drops_ground_and_keeps_walls():
    seq = SyntheticSequence("/tmp/syn-band", frames=3, walls=40)
    cfg = RepresentationConfig()
    sub = SubmapAccumulator(seq, cfg, plan_submaps(seq, cfg), [1]).submap(1)
    lo, hi = cfg.height_band
    v = cfg.voxel_size
    assert sub[:, 2].min() >= lo - v and sub[:, 2].max() <= hi + v
    ground = -seq.radar_mount.z  # ground points sit at vehicle z = 0
    assert not np.any(np.abs(sub[:, 2] - ground) < v / 2)


def test_submap_is_in_the_radar_frame():
    """One pillar at a known world position, seen from a vehicle with a rotated, offset radar."""
    pillar = np.array([20.0, 5.0])

    class Pillar(PoseSequence):
        radar_mount = Mount(x=1.0, y=-0.5, z=1.0, yaw=np.deg2rad(30))

        def lidar_scan(self, k):
            pose = self.lidar_poses[k]
            c, s = np.cos(pose[2]), np.sin(pose[2])
            d = pillar - pose[:2]
            local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
            z = np.linspace(0.5, 3.0, 6)
            return np.column_stack([np.tile(local, (6, 1)), z, np.ones(6)]).astype(np.float32)

    lp = np.column_stack([np.arange(5.0), np.full(5, 2.0), np.full(5, 0.4)])
    seq = Pillar([200_000], lp[[2]], np.arange(5) * 100_000, lp)
    cfg = RepresentationConfig()
    sub = SubmapAccumulator(seq, cfg, plan_submaps(seq, cfg), [0]).submap(0)
    m = seq.radar_mount
    rp = compose(lp[2], np.array([m.x, m.y, m.yaw]))
    c, s = np.cos(rp[2]), np.sin(rp[2])
    d = pillar - rp[:2]
    expected = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
    assert len(sub) >= 1
    assert np.all(np.linalg.norm(sub[:, :2] - expected, axis=1) <= cfg.voxel_size)


def test_keyframe_cache_carries_over_between_blocks(monkeypatch):
    seq = SyntheticSequence("/tmp/syn-cache", frames=16, walls=60)
    cfg = RepresentationConfig(submap_max_distance=20.0)
    plan = plan_submaps(seq, cfg)
    cache: dict = {}
    SubmapAccumulator(seq, cfg, plan, np.arange(0, 8), cache)
    first = set(cache)
    loaded: list[int] = []
    real = SubmapAccumulator._scan_keys
    monkeypatch.setattr(
        SubmapAccumulator, "_scan_keys", lambda self, k: loaded.append(k) or real(self, k)
    )
    second = SubmapAccumulator(seq, cfg, plan, np.arange(8, 16), cache)
    assert first & set(cache) and not first & set(loaded)  # the overlap was not reloaded
    fresh = SubmapAccumulator(seq, cfg, plan, np.arange(8, 16))
    for i in (8, 12, 15):
        np.testing.assert_array_equal(_rows(second.submap(i)), _rows(fresh.submap(i)))
