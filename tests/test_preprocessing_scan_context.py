"""The shared polar grid, radar area-averaging and lidar occupancy on hand-built cases."""

from __future__ import annotations

import numpy as np
import pytest

from radar2lidar.config import RepresentationConfig
from radar2lidar.datasets.base import RadarScan
from radar2lidar.preprocessing.polar_grid import PolarGrid
from radar2lidar.preprocessing.polar_images import (
    lidar_cell_counts,
    lidar_scan_context,
    quantise,
    radar_scan_context,
)

CFG = RepresentationConfig()


def navtech_like(power: np.ndarray, resolution: float, offset: float = 0.0) -> RadarScan:
    """A clockwise-spinning radar: beam a centred on bearing -2 pi (a + offset) / A (CCW)."""
    a = power.shape[0]
    bearings = -(np.arange(a) + offset) * 2 * np.pi / a
    return RadarScan(power.astype(np.float32), bearings, resolution, 0)


def test_sector_zero_is_forward_and_sectors_run_clockwise():
    g = PolarGrid.from_config(CFG)
    w = g.sector_width
    bearings = np.array([0.0, -0.5 * w, 0.5 * w, -np.pi / 2, np.pi / 2, np.pi, -1e-18, 2 * np.pi])
    assert g.sector_of_bearing(bearings).tolist() == [
        0,
        0,
        g.sectors - 1,  # just left of forward is the last sector
        g.sectors // 4,  # the right-hand side (y < 0) comes a quarter turn clockwise
        3 * g.sectors // 4,
        g.sectors // 2,
        0,
        0,
    ]
    xy = np.array([[10.0, 0.0], [0.0, -10.0], [0.0, 10.0], [79.99, 0.0], [80.0, 0.0]])
    rs = g.cell_index(xy)
    assert rs.tolist() == [5 * g.sectors, 5 * g.sectors + 30, 5 * g.sectors + 90, 39 * 120, -1]
    centres = g.cell_centre_xy(np.arange(40)[:, None], np.arange(120)[None, :]).reshape(-1, 2)
    assert np.array_equal(g.cell_index(centres), np.arange(40 * 120))


def test_lidar_occupancy_threshold_and_blanking():
    g = PolarGrid.from_config(CFG)
    cells = {(0, 3): 4, (5, 10): 2, (12, 60): 3, (30, 119): 7}
    pts = []
    for (r, s), count in cells.items():
        pts += [g.cell_centre_xy(r, s)] * count
    pts = np.array(pts)
    counts = lidar_cell_counts(pts, CFG)
    assert counts.sum() == sum(cells.values()) and counts[5, 10] == 2
    occ = lidar_scan_context(pts, CFG)
    assert occ.dtype == np.uint8
    assert {tuple(x) for x in np.argwhere(occ)} == {(0, 3), (12, 60), (30, 119)}
    occ2 = lidar_scan_context(pts, CFG.model_copy(update={"lidar_min_points": 2}))
    assert occ2[5, 10] == 1
    occ_blank = lidar_scan_context(pts, CFG.model_copy(update={"blank_rings": 1}))
    assert occ_blank[0].sum() == 0 and occ_blank[12, 60] == 1
    far = np.array([[100.0, 0.0]] * 5)
    assert lidar_scan_context(far, CFG).sum() == 0


def test_radar_downsampling_is_area_averaging():
    """Aligned case: 4 beams per sector (centred half a beam after each edge), 10 bins per
    ring -> exact block means."""
    cfg = CFG.model_copy(
        update={"rings": 4, "sectors": 6, "max_range": 8.0, "radar_normalise": "none"}
    )
    power = np.zeros((24, 60))  # 0.2 m bins, 12 m: the last 20 bins lie beyond max_range
    power[0, 0] = 1.0  # one bright bin: averaged over its 4 x 10 block, not kept or dropped
    power[8:12, 10:20] = 0.5  # a full block
    power[:, 45:] = 1.0  # beyond 8 m: cropped
    img = radar_scan_context(navtech_like(power, 0.2, offset=0.5), cfg)
    expected = np.zeros((4, 6))
    expected[0, 0] = 1.0 / 40
    expected[1, 2] = 0.5
    np.testing.assert_allclose(img, expected, atol=1e-6)


def test_radar_downsampling_unaligned_keeps_constants_and_means():
    """400 azimuths onto 120 sectors and 0.0438 m bins onto 2 m rings: no alias, no bias."""
    cfg = CFG.model_copy(update={"radar_normalise": "none"})
    res = 0.0438
    power = np.full((400, 3768), 0.3)
    img = radar_scan_context(navtech_like(power, res), cfg)
    np.testing.assert_allclose(img, 0.3, atol=1e-5)
    rng = np.random.default_rng(0)
    power = rng.uniform(0, 1, (400, 3768)).astype(np.float32)
    img = radar_scan_context(navtech_like(power, res), cfg)
    n_bins = int(np.ceil(80 / res))
    assert abs(img.mean() - power[:, :n_bins].mean()) < 2e-3
    assert img.std() < 0.05  # averaging ~150 samples per cell shrinks the noise (1/sqrt(12)/12)


def test_radar_minmax_scaling_and_quantise():
    power = np.random.default_rng(1).uniform(0.1, 0.4, (400, 2000))
    img = radar_scan_context(navtech_like(power, 0.0438), CFG)
    assert img.min() == 0.0 and img.max() == pytest.approx(1.0)
    assert radar_scan_context(navtech_like(np.zeros((400, 2000)), 0.0438), CFG).max() == 0.0
    q = quantise(img)
    assert q.dtype == np.uint8 and q.max() == 255


def test_wall_lands_in_the_same_cells_for_radar_and_lidar():
    """A wall 31 m away across sectors 20..22 (60-69 deg clockwise: front right), both sensors."""
    g = PolarGrid.from_config(CFG)
    cfg = CFG.model_copy(update={"radar_normalise": "none"})
    sectors, ring = [20, 21, 22], 15  # ring 15 covers 30-32 m
    res, n_az = 0.0438, 400
    # Lidar: points along the wall, several per cell.
    cw = np.linspace(20 * g.sector_width + 1e-3, 23 * g.sector_width - 1e-3, 60)
    rng_m = np.full_like(cw, 31.0)
    lidar_pts = np.column_stack([rng_m * np.cos(-cw), rng_m * np.sin(-cw)])
    occ = lidar_scan_context(lidar_pts, cfg)
    # Radar: the same wall, painted into the azimuths whose beams lie inside those sectors.
    power = np.zeros((n_az, 3768))
    az_cw = np.arange(n_az) * 2 * np.pi / n_az
    half = np.pi / n_az
    inside = (az_cw - half >= 20 * g.sector_width) & (az_cw + half <= 23 * g.sector_width)
    power[inside, int(30.5 / res) : int(31.5 / res)] = 1.0
    img = radar_scan_context(navtech_like(power, res), cfg)
    lidar_cells = {tuple(c) for c in np.argwhere(occ)}
    radar_cells = {tuple(c) for c in np.argwhere(img > 0)}
    assert lidar_cells == {(ring, s) for s in sectors}
    assert radar_cells == lidar_cells
    # And the wall really is to the front right (y < 0) of the radar.
    assert np.all(lidar_pts[:, 1] < 0) and np.all(lidar_pts[:, 0] > 0)


def test_resolution_comes_from_the_config():
    cfg = CFG.model_copy(update={"rings": 10, "sectors": 36, "max_range": 50.0})
    img = radar_scan_context(navtech_like(np.ones((400, 2000)), 0.05), cfg)
    assert img.shape == (10, 36)
    assert lidar_scan_context(np.array([[49.0, 0.0]] * 3), cfg)[9, 0] == 1


@pytest.mark.parametrize(
    ("rings", "max_range", "resolution", "n_bins"),
    [(40, 80.0, 0.0438, 3768), (7, 13.3, 0.2, 50), (50, 5.0, 0.3, 40), (3, 80.0, 0.0595, 500)],
)
def test_ring_means_match_a_dense_overlap_reference(rings, max_range, resolution, n_bins):
    """Rings wider or narrower than bins, scans shorter than max_range: overlap-weighted means."""
    from radar2lidar.preprocessing.polar_images import _ring_means

    grid = PolarGrid(rings, 8, max_range)
    power = np.random.default_rng(rings).uniform(0, 1, (5, n_bins)).astype(np.float32)
    n = min(n_bins, int(np.ceil(max_range / resolution)))
    ref = np.zeros((5, rings))
    for r in range(rings):
        lo, hi = r * grid.ring_width, (r + 1) * grid.ring_width
        w = np.clip(
            np.minimum(hi, (np.arange(n) + 1) * resolution)
            - np.maximum(lo, np.arange(n) * resolution),
            0,
            None,
        )
        if w.sum() > 0:
            ref[:, r] = power[:, :n] @ w / w.sum()
    np.testing.assert_allclose(_ring_means(power[:, :n], resolution, grid), ref, atol=1e-5)


def test_real_oxford_scans_match_the_measured_statistics(oxford_partial):
    """shared/real/README.md: the first 80 m resized to 40 x 120 has mean ~0.06, p99 ~0.26."""
    from radar2lidar.datasets.factory import open_sequence

    seq = open_sequence(oxford_partial)
    cfg = CFG.model_copy(update={"radar_normalise": "none"})
    imgs = np.stack([radar_scan_context(seq.radar(i), cfg) for i in range(len(seq))])
    assert imgs.shape == (len(seq), 40, 120)
    assert 0.05 < imgs.mean() < 0.075
    assert 0.22 < np.percentile(imgs, 99) < 0.30
    # Successive scans 2 m apart look alike; a scan and a mirrored copy (bearings flipped) less so.
    a, b = imgs[0] - imgs[0].mean(), imgs[1] - imgs[1].mean()
    mirrored = imgs[1][:, ::-1] - imgs[1].mean()
    assert (a * b).sum() > 2 * (a * mirrored).sum()
