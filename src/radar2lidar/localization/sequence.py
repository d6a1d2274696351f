"""Stage 4: sequence fusion. A discrete Bayes filter (an HMM forward pass, as in SeqSLAM's
successors) over the database places keeps the chosen places consistent with the motion.

The state is a spot of the database route (its places binned on a 1 m grid). Between two
scans the vehicle moves a known distance (from odometry); a spot can follow another when they
lie about that far apart, with Gaussian slack. The evidence of each scan is its best match
distance at every spot, standardised per scan so that methods with different distance scales
behave alike. For scan t the filter runs over the window of the last N scans only.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

STEP_SIGMA_M = 2.0  # slack between the odometry's step and the places' spacing
TELEPORT = 1e-3  # probability mass spread over every spot each step, so the filter can recover
SPOT_M = 1.0  # database frames in one cell of this size are one spot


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
    """Pairs of spots within reach of one step, with their distances."""

    def __init__(self, spots_xy: np.ndarray, reach_m: float):
        xy = np.asarray(spots_xy, np.float64)[:, :2]
        pairs = cKDTree(xy).query_ball_point(xy, reach_m)
        self.src = np.repeat(np.arange(len(xy)), [len(p) for p in pairs])
        self.dst = np.concatenate([np.asarray(p, np.int64) for p in pairs])
        self.dist = np.hypot(*(xy[self.dst] - xy[self.src]).T)
        self.size = len(xy)

    def transition(self, step_m: float) -> sparse.csr_matrix:
        """T [S, S] with T[dst, src] the chance of moving src -> dst by about `step_m`."""
        w = np.exp(-0.5 * ((self.dist - step_m) / STEP_SIGMA_M) ** 2)
        w /= np.bincount(self.src, weights=w, minlength=self.size)[self.src]
        return sparse.csr_matrix((w, (self.dst, self.src)), shape=(self.size, self.size))


def spots(places_xy: np.ndarray, cell_m: float = SPOT_M) -> tuple[np.ndarray, np.ndarray]:
    """(spot of each place [M], spot centres [S, 2]): the places binned on a `cell_m` grid.

    A drive that stops leaves many database frames at one spot. Filtering over frames would
    then favour the spots where the database vehicle stood longest (a random walk settles
    where the graph is densest); over spots, each stretch of road counts once.
    """
    xy = np.asarray(places_xy, np.float64)[:, :2]
    _, spot = np.unique(np.floor(xy / cell_m).astype(np.int64), axis=0, return_inverse=True)
    spot = spot.ravel()
    count = np.bincount(spot)
    centre = np.column_stack([np.bincount(spot, weights=xy[:, k]) / count for k in (0, 1)])
    return spot, centre


def sequence_filter(
    distances: np.ndarray, steps: np.ndarray, places_xy: np.ndarray, window: int
) -> tuple[np.ndarray, np.ndarray]:
    """(chosen place [Q], its spot's posterior probability [Q]) of each scan from the last
    `window` scans' evidence; window 1 is the single-scan choice. Within the chosen spot, the
    place is the scan's best match."""
    d = np.asarray(distances, np.float64)
    spot, centre = spots(places_xy)
    order = np.argsort(spot, kind="stable")
    starts = np.r_[0, np.flatnonzero(np.diff(spot[order])) + 1]
    like = evidence(np.minimum.reduceat(d[:, order], starts, axis=1))  # [Q, S]: a spot's best
    window = max(1, int(window))
    graph = PlaceGraph(centre, float(np.max(steps, initial=0.0)) + 3 * STEP_SIGMA_M)
    moves = [graph.transition(float(s)) for s in steps]
    # a scan taken before the vehicle moved on repeats the next one's view: it counts only as
    # much as the vehicle then moved (up to SPOT_M), so a stop is not many independent looks
    moved = np.clip(np.r_[np.asarray(steps, np.float64)[1:], 0.0] / SPOT_M, 0.0, 1.0)
    best = np.empty(len(d), np.int64)
    prob = np.empty(len(d), np.float64)
    for t in range(len(d)):
        first = max(0, t - window + 1)
        belief = like[first] ** (moved[first] if first < t else 1.0)
        for u in range(first + 1, t + 1):
            belief /= belief.sum()
            belief = (moves[u] @ belief) * (1 - TELEPORT) + TELEPORT / graph.size
            belief *= like[u] ** (moved[u] if u < t else 1.0)
        belief /= belief.sum()
        chosen = int(belief.argmax())
        best[t] = int(np.argmin(np.where(spot == chosen, d[t], np.inf)))
        if spot[best[t]] != chosen:  # no finite distance there: its first place
            best[t] = int(np.flatnonzero(spot == chosen)[0])
        prob[t] = float(belief[chosen])
    return best, prob
