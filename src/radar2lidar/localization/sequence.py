"""Stage 4: sequence fusion. A discrete Bayes filter (an HMM forward pass, as in SeqSLAM's
successors) over the database places keeps the chosen places consistent with the motion.

The state is a database place. Between two scans the vehicle moves a known distance (from
odometry); a place can follow another when they lie about that far apart, with Gaussian
slack. The evidence of each scan is its match distance to every candidate place, standardised per
scan so that methods with different distance scales behave alike. For scan t the filter runs
over the window of the last N scans, so each answer uses the N most recent scans only.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

STEP_SIGMA_M = 2.0  # slack between the odometry's step and the places' spacing
TELEPORT = 1e-3  # probability mass spread uniformly each step, so the filter can recover


def step_lengths(poses: np.ndarray) -> np.ndarray:
    """Distance moved since the previous scan, [N] (0 for the first)."""
    xy = np.asarray(poses, np.float64)[:, :2]
    return np.r_[0.0, np.hypot(*np.diff(xy, axis=0).T)]


def evidence(distances: np.ndarray) -> np.ndarray:
    """Likelihoods [Q, M] from match distances (lower = better; inf = not a candidate, which
    counts half as likely as the scan's least likely candidate)."""
    d = np.asarray(distances, np.float64)
    finite = np.isfinite(d)
    masked = np.where(finite, d, np.nan)
    best = np.nanmin(masked, axis=1, keepdims=True)
    spread = np.nanstd(masked, axis=1, keepdims=True) + 1e-9
    like = np.exp(-(masked - best) / spread)
    floor = 0.5 * np.nanmin(like, axis=1, keepdims=True)
    return np.where(finite, like, floor)


class PlaceGraph:
    """Pairs of database places within reach of one step, with their distances."""

    def __init__(self, places_xy: np.ndarray, reach_m: float):
        xy = np.asarray(places_xy, np.float64)[:, :2]
        pairs = cKDTree(xy).query_ball_point(xy, reach_m)
        self.src = np.repeat(np.arange(len(xy)), [len(p) for p in pairs])
        self.dst = np.concatenate([np.asarray(p, np.int64) for p in pairs])
        self.dist = np.hypot(*(xy[self.dst] - xy[self.src]).T)
        self.size = len(xy)

    def transition(self, step_m: float) -> sparse.csr_matrix:
        """T [M, M] with T[dst, src] the chance of moving src -> dst by about `step_m`."""
        w = np.exp(-0.5 * ((self.dist - step_m) / STEP_SIGMA_M) ** 2)
        w /= np.bincount(self.src, weights=w, minlength=self.size)[self.src]
        return sparse.csr_matrix((w, (self.dst, self.src)), shape=(self.size, self.size))


def sequence_filter(
    distances: np.ndarray, steps: np.ndarray, places_xy: np.ndarray, window: int
) -> tuple[np.ndarray, np.ndarray]:
    """(chosen place [Q], its posterior probability [Q]) of each scan from the last `window`
    scans' evidence; window 1 is the single-scan choice."""
    like = evidence(distances)
    q, m = like.shape
    window = max(1, int(window))
    graph = PlaceGraph(places_xy, float(np.max(steps, initial=0.0)) + 3 * STEP_SIGMA_M)
    moves = [graph.transition(float(s)) for s in steps]
    best = np.empty(q, np.int64)
    prob = np.empty(q, np.float64)
    for t in range(q):
        belief = like[max(0, t - window + 1)].copy()
        for u in range(max(0, t - window + 1) + 1, t + 1):
            belief /= belief.sum()
            belief = (moves[u] @ belief) * (1 - TELEPORT) + TELEPORT / m
            belief *= like[u]
        belief /= belief.sum()
        best[t], prob[t] = int(belief.argmax()), float(belief.max())
    return best, prob
