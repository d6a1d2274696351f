"""Keep freed memory in the process, so that a query's temporary arrays do not fault in again.

glibc hands every block above its mmap threshold straight back to the kernel, and trims the heap
when more than twice that lies free at its top. The threshold starts at 128 kB and rises only
when the process frees a larger block, so how fast a query runs depended on what the process had
done before. A query's re-rank allocates and frees a dozen arrays of a few MB each: in a fresh
process each one came back as fresh zeroed pages, and the re-rank ran three times slower
(`benchmarks/bench_allocator.py`, docs/benchmarks.md). Blocks above the mmap threshold
(database arrays) are still returned when freed; at most the trim threshold of free heap is
kept."""

from __future__ import annotations

import ctypes
import os
import platform

THRESHOLDS = {  # variable glibc reads at start-up: (mallopt parameter from malloc.h, value)
    "MALLOC_TRIM_THRESHOLD_": (-1, 256 << 20),  # M_TRIM_THRESHOLD
    "MALLOC_MMAP_THRESHOLD_": (-3, 32 << 20),  # M_MMAP_THRESHOLD; glibc's own moving ceiling
}


def on_glibc() -> bool:
    return platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"


def keep_freed_memory() -> bool:
    """Fix glibc's trim and mmap thresholds for this process and the processes it starts;
    whether they were set. A no-op off glibc, and where the user chose either of them."""
    if not on_glibc() or set(THRESHOLDS) & set(os.environ):
        return False
    libc = ctypes.CDLL(None)
    if not all(libc.mallopt(parameter, value) for parameter, value in THRESHOLDS.values()):
        return False
    # the spawned workers (simulation, prepare) start with them
    os.environ.update({name: str(value) for name, (_, value) in THRESHOLDS.items()})
    return True
