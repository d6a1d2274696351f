"""`keep_freed_memory`: a query's temporary arrays reuse freed memory instead of faulting in."""

from __future__ import annotations

import os
import platform
import subprocess
import sys

import pytest

from radar2lidar.allocator import THRESHOLDS, keep_freed_memory, on_glibc

FAULTS_PER_RERANK = """
import resource, sys
import numpy as np
from radar2lidar.allocator import keep_freed_memory
from radar2lidar.evaluation.rerank import shift_search
if sys.argv[1] == "keep":
    assert keep_freed_memory()
rng = np.random.default_rng(0)
database = rng.standard_normal((2000, 40, 120)).astype(np.float32)
candidates = rng.integers(0, len(database), (1, 100))
shift_search(database[:1], database, candidates)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    shift_search(database[:1], database, candidates)
print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 20)
"""

glibc = pytest.mark.skipif(not on_glibc(), reason="glibc only")


def faults_per_rerank(mode: str, **env: str) -> float:
    run = subprocess.run(
        [sys.executable, "-c", FAULTS_PER_RERANK, mode],
        capture_output=True,
        text=True,
        check=True,
        env={"PATH": "", **env},
    )
    return float(run.stdout.split()[-1])


@glibc
def test_kept_memory_spares_the_rerank_its_page_faults():
    # 100 candidates' embeddings are 1.9 MB a copy: glibc's defaults fault each copy in again
    assert faults_per_rerank("default") > 1000
    assert faults_per_rerank("keep") < 100


@glibc
def test_the_users_own_thresholds_are_left_alone(monkeypatch):
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "131072")
    assert keep_freed_memory() is False


def test_elsewhere_it_does_nothing(monkeypatch):
    monkeypatch.setattr(platform, "system", lambda: "Darwin")
    assert keep_freed_memory() is False


@glibc
def test_the_processes_it_starts_inherit_the_thresholds(monkeypatch):
    for name in THRESHOLDS:  # set, then removed: the test's end restores what was there
        monkeypatch.setenv(name, "")
        monkeypatch.delenv(name)
    assert keep_freed_memory()
    inherited = {name: os.environ[name] for name in THRESHOLDS}
    assert faults_per_rerank("default", **inherited) < 100  # a spawned worker's start-up
