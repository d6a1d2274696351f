"""One compiled 2-D cast of a fan of rays against the world's segments, shared by both sensors.

The world is 2.5-D, so one planar cast per azimuth serves every lidar beam and every radar range
bin of that azimuth. The kernel loops over segments (not rays): each segment visits only the rays
inside its angular span, so the cost is O(segments tested + hits), not rays x segments. A large
world's segment grid hands it only the segments near the origin (`World.near`); the exhaustive
cast over every segment is kept as the reference (`indexed=False`) and gives the same hits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from radar2lidar.simulation.world import World

TWO_PI = 2.0 * np.pi


@numba.njit(cache=True, nogil=True)
def _cast(  # pragma: no cover
    sx, sy, angle0, n_rays, ax, ay, bx, by, ids, max_range, max_hits, thin
):
    rng = np.full((n_rays, max_hits), np.inf, np.float32)
    seg = np.full((n_rays, max_hits), -1, np.int32)
    cosi = np.zeros((n_rays, max_hits), np.float32)
    cover = np.zeros((n_rays, max_hits), np.float32)
    count = np.zeros(n_rays, np.int32)
    far = np.full(n_rays, np.inf, np.float32)
    far_slot = np.zeros(n_rays, np.int32)
    dth = 2.0 * np.pi / n_rays
    r2max = max_range * max_range
    for s in ids:
        px = ax[s] - sx
        py = ay[s] - sy
        qx = bx[s] - sx
        qy = by[s] - sy
        dx = qx - px
        dy = qy - py
        length2 = dx * dx + dy * dy
        if length2 < 1e-12:
            continue
        t = -(px * dx + py * dy) / length2
        t = min(max(t, 0.0), 1.0)
        cx = px + t * dx
        cy = py + t * dy
        if cx * cx + cy * cy > r2max or cx * cx + cy * cy < 1e-6:
            continue
        a0 = np.arctan2(py, px)
        a1 = np.arctan2(qy, qx)
        span = (a1 - a0 + np.pi) % (2.0 * np.pi) - np.pi
        if span < 0:
            a0 = a1
            span = -span
        k0f = ((a0 - angle0) % (2.0 * np.pi)) / dth
        k_start = int(np.ceil(k0f))
        k_end = int(np.floor(k0f + span / dth))
        inv_len = 1.0 / np.sqrt(length2)
        if k_end < k_start:
            if not thin:
                continue
            # A segment narrower than the ray spacing: credit the nearest ray with its share.
            k_start = int(np.floor(k0f + 0.5 * span / dth + 0.5))
            k_end = k_start
            frac = span / dth
        else:
            frac = 1.0
        for kk in range(k_start, k_end + 1):
            k = kk % n_rays
            theta = angle0 + kk * dth
            ux = np.cos(theta)
            uy = np.sin(theta)
            denom = ux * dy - uy * dx
            if frac < 1.0:
                r = np.sqrt(cx * cx + cy * cy)
                ci = 1.0
            else:
                if abs(denom) < 1e-12:
                    continue
                r = (px * dy - py * dx) / denom
                ci = abs(denom) * inv_len
            if r <= 0.05 or r > max_range:
                continue
            c = count[k]
            if c < max_hits:
                slot = c
                count[k] = c + 1
            else:  # keep the nearest max_hits surfaces; far[k] is the farthest kept
                if r >= far[k]:
                    continue
                slot = far_slot[k]
            rng[k, slot] = r
            seg[k, slot] = s
            cosi[k, slot] = ci
            cover[k, slot] = frac
            if c >= max_hits - 1:  # the list is full: find its farthest entry again
                best = 0
                for h in range(1, max_hits):
                    if rng[k, h] > rng[k, best]:
                        best = h
                far[k] = rng[k, best]
                far_slot[k] = best
    for k in range(n_rays):  # sort each ray's surfaces by range; stable, as ties keep slot order
        for i in range(1, count[k]):
            r, s, ci, cv = rng[k, i], seg[k, i], cosi[k, i], cover[k, i]
            j = i - 1
            while j >= 0 and rng[k, j] > r:
                rng[k, j + 1], seg[k, j + 1] = rng[k, j], seg[k, j]
                cosi[k, j + 1], cover[k, j + 1] = cosi[k, j], cover[k, j]
                j -= 1
            rng[k, j + 1], seg[k, j + 1], cosi[k, j + 1], cover[k, j + 1] = r, s, ci, cv
    return rng, seg, cosi, cover


@dataclass
class Hits:
    """Per-ray surfaces sorted by range; padding has range inf and segment -1."""

    range: np.ndarray  # float32 [R, H]
    segment: np.ndarray  # int32 [R, H]
    cos_incidence: np.ndarray  # float32 [R, H]
    cover: np.ndarray  # float32 [R, H]: share of the ray's width the surface fills

    @property
    def valid(self) -> np.ndarray:
        return self.segment >= 0


def cast(
    world: World,
    origin: tuple[float, float],
    angle0: float,
    n_rays: int,
    max_range: float,
    max_hits: int = 24,
    thin: bool = False,
    indexed: bool = True,
) -> Hits:
    """Cast `n_rays` rays at world angles angle0 + 2*pi*k/n_rays (CCW) from `origin`.

    `thin=True` also credits segments narrower than the ray spacing to their nearest ray (the
    radar's wide beam sees a pole between two sub-rays; a lidar beam does not). `indexed=False`
    tests every segment of the world (the reference the grid is checked against).
    """
    if len(world) == 0:
        shape = (n_rays, max_hits)
        return Hits(
            np.full(shape, np.inf, np.float32),
            np.full(shape, -1, np.int32),
            np.zeros(shape, np.float32),
            np.zeros(shape, np.float32),
        )
    ids = world.near(origin, max_range) if indexed else None
    if ids is None:
        ids = np.arange(len(world))
    return Hits(
        *_cast(
            float(origin[0]),
            float(origin[1]),
            float(angle0),
            int(n_rays),
            world.a[:, 0],
            world.a[:, 1],
            world.b[:, 0],
            world.b[:, 1],
            ids.astype(np.int64, copy=False),
            float(max_range),
            int(max_hits),
            bool(thin),
        )
    )
