"""Keep freed memory in the process, so that a query's temporary arrays do not fault in again.

glibc hands every block above its mmap threshold straight back to the kernel, and trims the heap
when more than twice that lies free at its top. The threshold starts at 128 kB and rises only
when the process frees a larger block, so how fast a query runs depended on what the process had
done before. A query's re-rank allocates and frees a dozen arrays of a few MB each: in a fresh
process each one came back as fresh zeroed pages, and the re-rank ran three times slower
(`benchmarks/bench_allocator.py`, docs/benchmarks.md). Blocks above `MMAP_THRESHOLD`
(database arrays) are still returned when freed; at most `TRIM_THRESHOLD` of free heap is
kept."""

from __future__ import annotations

import ctypes
import os
import platform

M_TRIM_THRESHOLD = -1  # mallopt parameters, from glibc's malloc.h
M_MMAP_THRESHOLD = -3
TRIM_THRESHOLD = 256 << 20
MMAP_THRESHOLD = 32 << 20  # glibc's own ceiling for its moving threshold on 64-bit systems


def keep_freed_memory() -> bool:
    """Fix glibc's trim and mmap thresholds for this process and the processes it starts;
    whether they were set. A no-op off glibc, and where the user chose them
    (MALLOC_TRIM_THRESHOLD_ or MALLOC_MMAP_THRESHOLD_ set)."""
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    if {"MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_"} & set(os.environ):
        return False
    libc = ctypes.CDLL(None)
    if not (
        libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD)
        and libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)
    ):
        return False
    # glibc reads these at start-up: the spawned workers (simulation, prepare) start with them
    os.environ["MALLOC_TRIM_THRESHOLD_"] = str(TRIM_THRESHOLD)
    os.environ["MALLOC_MMAP_THRESHOLD_"] = str(MMAP_THRESHOLD)
    return True
