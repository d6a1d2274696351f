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


@pytest.fixture
def oxford_partial(real_dir: Path) -> Path:
    p = real_dir / "oxford-radar-partial"
    if not p.is_dir():
        pytest.skip(f"{p} not found")
    return p


@pytest.fixture
def real_maps(real_dir: Path) -> Path:
    p = real_dir / "maps"
    if not p.is_dir():
        pytest.skip(f"{p} not found")
    return p
