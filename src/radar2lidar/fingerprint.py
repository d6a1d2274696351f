"""Short content hashes of arrays: how outputs tell whether they were made from the same inputs."""

from __future__ import annotations

import hashlib

import numpy as np


def array_digest(*arrays: np.ndarray, extra: str = "") -> str:
    """16 hex digits of sha256 over each array's shape and bytes, then `extra`."""
    h = hashlib.sha256()
    for a in arrays:
        arr = np.ascontiguousarray(a)
        h.update(str(arr.shape).encode())
        h.update(arr.tobytes())
    h.update(extra.encode())
    return h.hexdigest()[:16]
