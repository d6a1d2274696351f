"""The cross-modal realism measure: exact on hand-built cases, and the real scans' figures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from radar2lidar.cli.main import app
from radar2lidar.simulation.realism import cross_modal_measure

REAL_MEASURE_BANDS = {  # the 11 real scans against the real Oxford map (docs/benchmarks.md)
    "true_distance": (0.44, 0.52),
    "margin": (-0.03, 0.06),
    "bright_near_lidar": (0.75, 0.92),
}
TWIN_MEASURE_BANDS = {  # the calibrated radar simulated at the real scans' poses (the same)
    "true_distance": (0.45, 0.53),
    "margin": (-0.04, 0.05),
    "mean": (0.10, 0.16),
    "bright_near_lidar": (0.72, 0.90),
}


def _places(n: int = 12, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Sparse random lidar-like images of n places 10 m apart along a line."""
    rng = np.random.default_rng(seed)
    lidar = (rng.random((n, 40, 120)) < 0.08).astype(np.float32)
    xy = np.column_stack([np.arange(n) * 10.0, np.zeros(n)])
    return lidar, xy


def test_radar_equal_to_lidar_is_a_perfect_match_at_any_yaw():
    lidar, xy = _places()
    radar = np.roll(lidar, 17, axis=2)  # every scan turned by 17 sectors
    m = cross_modal_measure(radar, xy + [0.5, 0.0], lidar, xy)
    assert m["scans"] == len(lidar) and m["true_index"] == list(range(len(lidar)))
    assert m["mean"]["true_distance"] == pytest.approx(0.0, abs=1e-5)
    assert m["mean"]["margin"] > 0.5
    assert m["mean"]["bright_near_lidar"] == pytest.approx(1.0)


def test_unrelated_radar_has_no_margin_and_few_returns_near_lidar():
    lidar, xy = _places()
    radar, _ = _places(seed=1)
    m = cross_modal_measure(radar, xy, lidar, xy)
    assert abs(m["mean"]["margin"]) < 0.05
    assert m["mean"]["bright_near_lidar"] < 0.6  # chance: 1 - 0.92^9
    assert m["mean"]["mean"] == pytest.approx(radar.mean(), rel=1e-5)
    with pytest.raises(ValueError, match="no radar scan"):
        cross_modal_measure(radar, xy + [1e4, 0.0], lidar, xy)


@pytest.mark.slow
def test_real_scans_measure_inside_their_bands(oxford_partial: Path, real_maps: Path, tmp_path):
    """The CLI end to end on the real samples, with a short database (the route's first 200
    frames: the scans' stretch and places beyond 25 m): the real scans' figures and those of
    their calibrated simulated twins lie in fixed bands, and the calibration at least halved the
    twins' gaps to the real scans in brightness and in bright cells near lidar."""
    oxford = real_maps / "oxford"
    args = ["simulate", "--preset", "cpu", "--compare-real", str(oxford_partial), "--map",
            str(oxford / "map.yaml"), "--poses", str(oxford / "poses_seq01.txt"), "--stride",
            "2", "--max-frames", "200", "--out", str(tmp_path / "xm"), "--no-progress"]  # fmt: skip
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    res = json.loads((tmp_path / "xm" / "cross_modal_realism.json").read_text())
    real, original, twin = (res[k]["mean"] for k in ("real", "original", "calibrated"))
    assert res["real"]["scans"] == res["calibrated"]["scans"] == 11
    for key, (lo, hi) in REAL_MEASURE_BANDS.items():
        assert lo <= real[key] <= hi, (key, real[key])
    for key, (lo, hi) in TWIN_MEASURE_BANDS.items():
        assert lo <= twin[key] <= hi, (key, twin[key])
    for key in ("mean", "bright_near_lidar"):  # the calibration at least halved these gaps
        assert abs(twin[key] - real[key]) < 0.5 * abs(original[key] - real[key]), key
    assert (tmp_path / "xm" / res["figure"]).stat().st_size > 10_000


def test_compare_real_with_a_map_needs_the_route(tmp_path):
    (tmp_path / "real").mkdir()
    (tmp_path / "map.yaml").write_text("image: map.png\n")
    args = ["simulate", "--compare-real", str(tmp_path / "real"), "--map",
            str(tmp_path / "map.yaml"), "--out", str(tmp_path / "xm")]  # fmt: skip
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 2 and "--poses" in r.output
    assert not (tmp_path / "xm").exists()
