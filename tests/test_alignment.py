"""Aligning a drive to a map by its trajectory: the closed-form fit and the multi-start ICP."""

from __future__ import annotations

import numpy as np
import pytest

from radar2lidar.alignment import align_track, poses_along_track
from radar2lidar.geometry import fit_rigid_2d, inverse, transform_points, wrap_angle


def _route(n: int = 6000) -> np.ndarray:
    """A 3-4 km loop with bends of several radii and no symmetry (so the fit is unique)."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    x = 500 * np.cos(t) + 160 * np.cos(3 * t + 1.0) + 40 * np.sin(7 * t)
    y = 350 * np.sin(t) + 120 * np.sin(2 * t + 0.4)
    return np.column_stack([x, y])


def test_fit_rigid_2d_is_exact_without_noise():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(50, 2)) * 30
    truth = np.array([12.5, -7.0, 2.9])
    np.testing.assert_allclose(fit_rigid_2d(src, transform_points(truth, src)), truth, atol=1e-9)
    with pytest.raises(ValueError, match="two or more"):
        fit_rigid_2d(src[:1], src[:1])


@pytest.mark.parametrize("truth", [(4_684_000.0, -3_367_000.0, 2.63), (-250.0, 80.0, -0.7)])
def test_icp_recovers_a_known_transform_under_half_a_metre_of_noise(truth):
    rng = np.random.default_rng(1)
    route = _route()
    truth = np.array(truth)
    # another drive of the same route: starting a third of the way round, 2.5 km, 1 fix per m
    part = route[2000:4600]
    clean = transform_points(inverse(truth), part)  # the drive in its own (UTM-like) frame
    fit = align_track(clean + rng.normal(scale=0.5, size=part.shape), route)
    err = np.linalg.norm(transform_points(fit.transform, clean) - part, axis=1)
    assert err.max() < 0.1  # every point of the drive lands within 0.1 m of its true place
    assert abs(np.degrees(wrap_angle(fit.transform[2] - truth[2]))) < 0.1
    assert fit.median_residual_m < 0.5 and fit.inlier_share > 0.95


def test_a_track_off_the_route_is_reported_by_its_residuals():
    rng = np.random.default_rng(2)
    track = rng.normal(size=(500, 2)).cumsum(axis=0) * 5  # a random walk: no such road
    fit = align_track(track, _route())
    assert fit.median_residual_m > 2.0


def test_poses_along_track_interpolate_and_face_the_motion():
    t = np.arange(0, 10_000_000, 200_000)  # 5 Hz for 10 s
    xy = np.column_stack([np.zeros(len(t)), 3.0 * t / 1e6])  # 3 m/s along +y
    poses = poses_along_track(np.array([1_100_000, 5_000_000]), t, xy)
    np.testing.assert_allclose(poses[:, 1], [3.3, 15.0], atol=1e-9)
    np.testing.assert_allclose(poses[:, 2], np.pi / 2, atol=1e-9)
    with pytest.raises(ValueError, match="outside the track"):
        poses_along_track(np.array([10_500_000]), t, xy)
