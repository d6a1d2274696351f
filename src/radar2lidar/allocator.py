"""Keep freed memory in the process, so that a query's temporary arrays do not fault in again.

glibc hands every block above its mmap threshold (at most 32 MB, raised as blocks are freed)
straight back to the kernel, and trims the heap when more than twice that lies free at its top.
A query's re-rank allocates and frees a dozen arrays of a few MB each, so every query asked the
kernel for fresh zeroed pages again: on the 2-core VM the shift search and the Scan Context term
of 100 candidates took 9.5 and 10.8 ms, against 2.2 and 1.8 ms with the thresholds fixed here
(`benchmarks/bench_allocator.py`). Blocks above `MMAP_THRESHOLD` (database arrays) are still
returned when freed; at most `TRIM_THRESHOLD` of free heap is kept.
"""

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
