"""Training tuples from prepared sequences whose poses share one frame (one place, many sessions).

positive: another frame within `positive_radius` of the anchor (any session);
negative: a frame farther than `negative_radius`; a `hard_negative_fraction` of them come from
the anchor's own sequence within +-`hard_negative_window` frames (just driven past: similar
layout, different place); the rest from anywhere;
other (DiSCO's quadruplet only): a frame farther than `negative_radius` from anchor, positive
and negative.
Indices are global over the concatenated sequences; radar and lidar share them (same frames).
Every draw comes from the generator passed in, so an epoch's tuples depend only on its seed.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

from radar2lidar.config import TrainingConfig

_MAX_REDRAWS = 64


class TupleSampler:
    """Draw (anchor, positive, negative, other) index arrays from poses of several sequences."""

    def __init__(self, poses: Sequence[np.ndarray], cfg: TrainingConfig):
        self.cfg = cfg
        self.xy = np.concatenate([np.asarray(p, np.float64)[:, :2] for p in poses])
        lengths = np.array([len(p) for p in poses])
        self.seq_start = np.repeat(np.cumsum(lengths) - lengths, lengths)
        self.seq_end = np.repeat(np.cumsum(lengths), lengths)
        tree = cKDTree(self.xy)
        near = tree.query_ball_point(self.xy, cfg.positive_radius)
        # CSR list of positives per frame, the frame itself removed.
        counts = np.array([len(n) for n in near]) - 1
        flat = np.concatenate([np.asarray(n, np.int64) for n in near])
        owner = np.repeat(np.arange(len(self.xy)), counts + 1)
        keep = flat != owner
        self.pos_idx = flat[keep]
        self.pos_ptr = np.concatenate([[0], np.cumsum(counts)])
        self.anchors = np.flatnonzero(counts > 0)
        if len(self.anchors) == 0:
            raise ValueError(
                f"no frame has another frame within {cfg.positive_radius} m: "
                "training needs revisits (several sessions of one place, or loops)"
            )

    def __len__(self) -> int:
        return len(self.anchors)

    def _far(self, idx: np.ndarray, *refs: np.ndarray) -> np.ndarray:
        r2 = self.cfg.negative_radius**2
        return np.all([((self.xy[idx] - self.xy[r]) ** 2).sum(1) > r2 for r in refs], axis=0)

    def _random_far(self, rng: np.random.Generator, *refs: np.ndarray) -> np.ndarray:
        """Uniform frames farther than negative_radius from every ref, by vectorised redraws."""
        out = rng.integers(0, len(self.xy), len(refs[0]))
        bad = ~self._far(out, *refs)
        for _ in range(_MAX_REDRAWS):
            if not bad.any():
                return out
            out[bad] = rng.integers(0, len(self.xy), int(bad.sum()))
            bad = ~self._far(out, *refs)
        if bad.any():
            raise ValueError(
                f"could not find frames farther than {self.cfg.negative_radius} m: "
                "the training route is too small"
            )
        return out

    def sample(self, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """n tuples; anchors cycle through a shuffled list so every anchor gets used."""
        reps = -(-n // len(self.anchors))
        anchor = np.concatenate([rng.permutation(self.anchors) for _ in range(reps)])[:n]
        count = self.pos_ptr[anchor + 1] - self.pos_ptr[anchor]
        positive = self.pos_idx[self.pos_ptr[anchor] + rng.integers(0, count)]
        negative = self._random_far(rng, anchor)
        # Hard negatives: same sequence, within the time window, yet far away.
        hard = rng.random(n) < self.cfg.hard_negative_fraction
        w = self.cfg.hard_negative_window
        for _ in range(8):
            if not hard.any():
                break
            cand = anchor[hard] + rng.integers(-w, w + 1, int(hard.sum()))
            ok = (cand >= self.seq_start[anchor[hard]]) & (cand < self.seq_end[anchor[hard]])
            ok[ok] &= self._far(cand[ok], anchor[hard][ok])
            rows = np.flatnonzero(hard)[ok]
            negative[rows] = cand[ok]
            hard[rows] = False
        other = self._random_far(rng, anchor, positive, negative)
        return {"anchor": anchor, "positive": positive, "negative": negative, "other": other}
