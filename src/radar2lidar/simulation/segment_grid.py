"""A uniform grid over a world's segments, so that a cast visits only the segments near its origin.

A map world holds hundreds of thousands of segments (513,000 for the KAIST map) and a sensor
sees those within its range. The cast kernel tests every segment it is handed, so handing it
only the segments of the grid cells under the range's square makes a cast cost O(segments in
range) instead of O(world). Candidates come back in ascending order, the order the kernel would
meet them in the whole world, so ties between equally distant surfaces resolve the same way and
the indexed cast is identical to the exhaustive one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CELL_M = 16.0  # a tenth of a radar's range: few cells per cast, few segments per cell
MARGIN_M = 1.0  # the query square grows by this, so rounding never drops a segment at its edge


@dataclass(frozen=True)
class SegmentGrid:
    """Each segment listed in every cell its bounding box overlaps (row-major cells, CSR)."""

    origin: np.ndarray  # float64 (2,): world xy of cell (0, 0)'s lower corner
    cell: float
    columns: int
    rows: int
    starts: np.ndarray  # int64 [rows * columns + 1]: cell k's ids are ids[starts[k]:starts[k+1]]
    ids: np.ndarray  # int32, ascending within each cell
    n_segments: int

    @classmethod
    def build(cls, a: np.ndarray, b: np.ndarray, cell: float = CELL_M) -> SegmentGrid:
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        origin = lo.min(axis=0) if len(a) else np.zeros(2)
        first = np.floor((lo - origin) / cell).astype(np.int64)
        last = np.floor((hi - origin) / cell).astype(np.int64)
        columns, rows = (last.max(axis=0) + 1).tolist() if len(a) else (1, 1)
        span = last - first + 1
        count = span[:, 0] * span[:, 1]
        seg = np.repeat(np.arange(len(a), dtype=np.int32), count)
        k = np.arange(len(seg)) - np.repeat(np.cumsum(count) - count, count)
        width = np.repeat(span[:, 0], count)
        col = np.repeat(first[:, 0], count) + k % width
        row = np.repeat(first[:, 1], count) + k // width
        key = row * columns + col
        order = np.argsort(key, kind="stable")  # stable: ids stay ascending within a cell
        starts = np.zeros(rows * columns + 1, np.int64)
        np.cumsum(np.bincount(key, minlength=rows * columns), out=starts[1:])
        return cls(origin, float(cell), columns, rows, starts, seg[order], len(a))

    def near(self, x: float, y: float, radius: float) -> np.ndarray:
        """Ascending int64 ids of the segments listed in the cells under the square of
        half-side `radius` + MARGIN_M around (x, y): every segment within `radius` is there."""
        reach = radius + MARGIN_M
        c0, r0 = np.floor((np.array([x, y]) - reach - self.origin) / self.cell).astype(int)
        c1, r1 = np.floor((np.array([x, y]) + reach - self.origin) / self.cell).astype(int)
        c0, c1 = max(c0, 0), min(c1, self.columns - 1)
        r0, r1 = max(r0, 0), min(r1, self.rows - 1)
        if c0 > c1 or r0 > r1:
            return np.zeros(0, np.int64)
        rows = np.arange(r0, r1 + 1) * self.columns
        firsts, ends = self.starts[rows + c0], self.starts[rows + c1 + 1]
        parts = [self.ids[s:e] for s, e in zip(firsts, ends, strict=True)]
        listed = np.zeros(self.n_segments, bool)
        listed[np.concatenate(parts)] = True
        return np.flatnonzero(listed)
