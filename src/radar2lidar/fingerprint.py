"""Short content hashes of arrays: how outputs tell whether they were made from the same inputs."""

from __future__ import annotations

import hashlib

import numpy as np


def array_digest(*arrays: np.ndarray, extra: str = "") -> str:
    """16 hex digits of sha256 over each array's shape and bytes, then `extra`. The bytes are
    hashed in place (no copy), so a memory-mapped 4 GB bank costs one read, not 4 GB of RAM."""
    h = hashlib.sha256()
    for a in arrays:
        arr = np.ascontiguousarray(a)
        h.update(str(arr.shape).encode())
        h.update(arr.reshape(-1).view(np.uint8))
    h.update(extra.encode())
    return h.hexdigest()[:16]
