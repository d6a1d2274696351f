"""Simulated town radar against the real Oxford scans: intensity statistics inside 80 m."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from radar2lidar.cli.main import app
from radar2lidar.datasets.conventions import OXFORD_RANGE_RESOLUTION_SDK
from radar2lidar.simulation.realism import (
    REAL_BANDS,
    intensity_stats,
    real_oxford_scans,
    town_scan_sample,
    widened,
)


@pytest.fixture(scope="module")
def simulated():
    return town_scan_sample(seeds=(0, 1, 2, 3), n_each=8)  # 32 sweeps from four towns


def test_real_scans_have_the_published_figures(oxford_partial: Path):
    real = intensity_stats(real_oxford_scans(oxford_partial), OXFORD_RANGE_RESOLUTION_SDK)
    for key, band in REAL_BANDS.items():
        lo, hi = band
        assert lo - 0.005 <= real[key] <= hi + 0.005, (key, real[key])


def test_simulated_town_lands_in_the_widened_bands(simulated):
    """The bands are fixed numbers (the real scans are checked against them above), so this
    check runs even where the real files are absent."""
    scans, res = simulated
    sim = intensity_stats(scans, res)
    for key, band in REAL_BANDS.items():
        lo, hi = widened(band)
        assert lo <= sim[key] <= hi, (key, sim[key])


def test_compare_real_cli_writes_the_figure(oxford_partial: Path, tmp_path: Path):
    out = tmp_path / "cmp.png"
    r = CliRunner().invoke(
        app, ["simulate", "--compare-real", str(oxford_partial), "--out", str(out)]
    )
    assert r.exit_code == 0, r.output
    assert out.stat().st_size > 10_000 and "median" in r.output


def test_simulate_cli_tiny_town(tmp_path: Path):
    out = tmp_path / "town"
    r = CliRunner().invoke(
        app,
        [
            "simulate",
            "--preset",
            "cpu",
            "--world",
            "town",
            "--sessions",
            "1",
            "--seed",
            "2",
            "--layout",
            "oxford",
            "--max-frames",
            "2",
            "--out",
            str(out),
            "--no-progress",
            "--set",
            "simulation.route_length=100",
        ],
    )
    assert r.exit_code == 0, r.output
    assert (out / "session_00" / "radar").is_dir() and (out / "config.yaml").is_file()
    assert "layout: oxford" in (out / "config.yaml").read_text()


def test_simulate_cli_errors_are_one_line(tmp_path: Path):
    r = CliRunner().invoke(app, ["simulate", "--world", "map", "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "--map" in r.output
