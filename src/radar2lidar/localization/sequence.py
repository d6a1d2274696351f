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
    """Pairs of spots within `reach_m` of each other, with their distances."""

    def __init__(self, spots_xy: np.ndarray, reach_m: float):
        xy = np.asarray(spots_xy, np.float64)[:, :2]
        pairs = cKDTree(xy).query_ball_point(xy, reach_m)
        self.src = np.repeat(np.arange(len(xy)), [len(p) for p in pairs])
        self.dst = np.concatenate([np.asarray(p, np.int64) for p in pairs])
        self.dist = np.hypot(*(xy[self.dst] - xy[self.src]).T)
        self.size, self.reach_m = len(xy), float(reach_m)

    def transition(self, step_m: float) -> sparse.csr_matrix:
        """T [S, S] with T[dst, src] the chance of moving src -> dst by about `step_m`: a
        Gaussian in the pair's distance, cut at `reach(step_m)`, which the graph must cover."""
        near = self.dist <= reach(step_m)
        src, dst = self.src[near], self.dst[near]
        w = np.exp(-0.5 * ((self.dist[near] - step_m) / STEP_SIGMA_M) ** 2)
        w /= np.bincount(src, weights=w, minlength=self.size)[src]  # a spot reaches itself
        return sparse.csr_matrix((w, (dst, src)), shape=(self.size, self.size))


def reach(step_m: float) -> float:
    """How far from its spot one step of `step_m` may end."""
    return float(step_m) + 3 * STEP_SIGMA_M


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


class SequenceFilter:
    """One database's spots and the graph between them, built once, so that a running robot's
    scans each cost only their own evidence, one transition and the window's products."""

    def __init__(self, places_xy: np.ndarray, reach_m: float = 0.0):
        self.spot, self.centre = spots(places_xy)
        self.order = np.argsort(self.spot, kind="stable")
        self.starts = np.r_[0, np.flatnonzero(np.diff(self.spot[self.order])) + 1]
        self.graph = PlaceGraph(self.centre, reach_m) if reach_m > 0 else None

    def likelihood(self, distances: np.ndarray) -> np.ndarray:
        """Evidence at every spot [Q, S]: its best place's match distance, standardised."""
        d = np.asarray(distances, np.float64)
        return evidence(np.minimum.reduceat(d[:, self.order], self.starts, axis=1))

    def transition(self, step_m: float) -> sparse.csr_matrix:
        """The move into a scan `step_m` after the one before; a step beyond the graph's reach
        rebuilds it with room to spare, as the first steps of a drive do."""
        if self.graph is None or reach(step_m) > self.graph.reach_m:
            self.graph = PlaceGraph(self.centre, 1.5 * reach(step_m))
        return self.graph.transition(step_m)

    def choose(
        self,
        like: np.ndarray,
        moves: list[sparse.csr_matrix],
        steps: np.ndarray,
        distances: np.ndarray,
    ) -> tuple[int, float]:
        """(chosen place, its spot's posterior) of a window's last scan: `like` [W, S] of the
        window's scans, oldest first; `moves` [W - 1] the transitions into each scan after the
        first; `steps` [W] each scan's step; `distances` [M] the last scan's. Within the chosen
        spot, the place is the scan's best match."""
        # a scan taken before the vehicle moved on repeats the next one's view: it counts only as
        # much as the vehicle then moved (up to SPOT_M), so a stop is not many independent looks
        moved = np.r_[np.clip(np.asarray(steps, np.float64)[1:] / SPOT_M, 0.0, 1.0), 1.0]
        belief = like[0] ** moved[0]
        for u in range(1, len(like)):
            belief /= belief.sum()
            belief = (moves[u - 1] @ belief) * (1 - TELEPORT) + TELEPORT / len(belief)
            belief *= like[u] ** moved[u]
        belief /= belief.sum()
        chosen = int(belief.argmax())
        best = int(np.argmin(np.where(self.spot == chosen, distances, np.inf)))
        if self.spot[best] != chosen:  # no finite distance there: its first place
            best = int(np.flatnonzero(self.spot == chosen)[0])
        return best, float(belief[chosen])


def sequence_filter(
    distances: np.ndarray, steps: np.ndarray, places_xy: np.ndarray, window: int
) -> tuple[np.ndarray, np.ndarray]:
    """(chosen place [Q], its spot's posterior probability [Q]) of each scan from the last
    `window` scans' evidence; window 1 is the single-scan choice."""
    d = np.asarray(distances, np.float64)
    steps = np.asarray(steps, np.float64)
    filt = SequenceFilter(places_xy, reach(float(np.max(steps, initial=0.0))))
    like = filt.likelihood(d)
    moves = [filt.transition(float(s)) for s in steps]
    window = max(1, int(window))
    best = np.empty(len(d), np.int64)
    prob = np.empty(len(d), np.float64)
    for t in range(len(d)):
        first = max(0, t - window + 1)
        span = slice(first, t + 1)
        best[t], prob[t] = filt.choose(like[span], moves[first + 1 : t + 1], steps[span], d[t])
    return best, prob
