"""Shared fixtures: the real samples beside the checkout, skipped cleanly when absent."""

from __future__ import annotations

from pathlib import Path

import pytest

REAL = Path(__file__).resolve().parents[1].parent / "shared" / "real"


@pytest.fixture
def real_dir() -> Path:
    if not REAL.is_dir():
        pytest.skip(f"real samples not found at {REAL}")
    return REAL


def _real_subdir(real_dir: Path, name: str) -> Path:
    p = real_dir / name
    if not p.is_dir():
        pytest.skip(f"{p} not found")
    return p


@pytest.fixture
def oxford_partial(real_dir: Path) -> Path:
    return _real_subdir(real_dir, "oxford-radar-partial")


@pytest.fixture
def real_maps(real_dir: Path) -> Path:
    return _real_subdir(real_dir, "maps")
