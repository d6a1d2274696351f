"""A spinning multi-beam lidar: first-surface returns with occlusion, ground hits, range noise,
intensity and lidar-only weather (fog and rain shorten range, drop returns, add near clutter).

One 2-D cast per column serves all beams: a beam at elevation e reaches height h + r tan(e) at
horizontal range r and stops at the first surface whose height span contains that height.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numba
import numpy as np

from radar2lidar.simulation.raycast import cast
from radar2lidar.simulation.world import World, material_table


@dataclass(frozen=True)
class LidarModel:
    name: str
    elevations_deg: tuple[float, ...]
    columns: int
    max_range: float
    range_noise: float = 0.02  # metres, 1 sigma
    min_range: float = 1.0
    dropout: float = 0.01
    max_surfaces: int = 16  # nearest surfaces per column tried by the beams (beams pass low ones)

    def with_columns(self, columns: int | None) -> LidarModel:
        if columns is None:
            return self
        return replace(self, columns=int(columns))


LIDAR_PRESETS: dict[str, LidarModel] = {
    # Velodyne HDL-32E: 32 beams -30.67..+10.67 deg; ~1800 firings per turn at 10 Hz.
    "hdl32": LidarModel("hdl32", tuple(np.linspace(-30.67, 10.67, 32).tolist()), 1800, 100.0),
    # Ouster OS1-64: 64 beams over +-16.6 deg, 1024 columns.
    "os1-64": LidarModel(
        "os1-64", tuple(np.linspace(-16.6, 16.6, 64).tolist()), 1024, 120.0, range_noise=0.015
    ),
}

WEATHER = {  # visibility (m) drives dropouts; clutter = share of beams returning from droplets
    "clear": {"visibility": np.inf, "clutter": 0.0, "noise": 0.0},
    "rain": {"visibility": 90.0, "clutter": 0.01, "noise": 0.02},
    "fog": {"visibility": 35.0, "clutter": 0.04, "noise": 0.03},
}


@numba.njit(cache=True, nogil=True)
def _first_surfaces(rng, seg, cosi, z0, z1, tan_e, height):  # pragma: no cover
    """Per column and beam, the range, segment and incidence of the nearest surface whose
    height span holds the beam; range inf (and the column's first slot) where none does."""
    n_cols, n_hits = rng.shape
    n_beams = tan_e.shape[0]
    r_obj = np.full((n_cols, n_beams), np.inf, np.float32)
    seg_obj = np.empty((n_cols, n_beams), np.int32)
    cos_obj = np.empty((n_cols, n_beams), np.float32)
    for c in range(n_cols):
        for b in range(n_beams):
            seg_obj[c, b] = max(seg[c, 0], 0)
            cos_obj[c, b] = cosi[c, 0]
            for h in range(n_hits):
                s = seg[c, h]
                if s < 0:  # hits are sorted by range: the rest is padding
                    break
                z = height + np.float64(rng[c, h]) * tan_e[b]
                if z >= z0[s] and z <= z1[s]:
                    r_obj[c, b] = rng[c, h]
                    seg_obj[c, b] = s
                    cos_obj[c, b] = cosi[c, h]
                    break
    return r_obj, seg_obj, cos_obj


def first_surfaces_reference(rng, seg, cosi, z0, z1, tan_e, height):
    """`_first_surfaces` in numpy over [columns, beams, hits], the reference it is tested
    against (and timed against in benchmarks/bench_simulate.py)."""
    valid = seg >= 0
    seg = np.maximum(seg, 0)
    z = height + rng[:, None, :] * tan_e[None, :, None]  # [C, B, H]
    ok = (z >= z0[seg][:, None, :]) & (z <= z1[seg][:, None, :]) & valid[:, None, :]
    first = np.argmax(ok, axis=2)  # [C, B]
    r_obj = np.where(ok.any(axis=2), np.take_along_axis(rng, first, axis=1), np.inf)
    return r_obj, np.take_along_axis(seg, first, axis=1), np.take_along_axis(cosi, first, axis=1)


def simulate_lidar(
    world: World,
    xy: tuple[float, float],
    yaw: float,
    height: float,
    model: LidarModel,
    rng: np.random.Generator,
    weather: str = "clear",
) -> np.ndarray:
    """One sweep as float32 [M, 4] (x, y, z, intensity 0-255) in a level frame at the sensor.

    x is the sensor's forward axis (world angle `yaw`), z is up, `height` is above the ground.
    """
    c = model.columns
    hits = cast(world, xy, yaw, c, model.max_range, max_hits=model.max_surfaces)
    az = np.arange(c) * (2 * np.pi / c)
    elev = np.deg2rad(np.asarray(model.elevations_deg))
    r_obj, seg_obj, cos_obj = _first_surfaces(
        hits.range, hits.segment, hits.cos_incidence, world.z0, world.z1, np.tan(elev), height
    )
    tan_b = np.tan(elev)[None, :]
    r_ground = np.where(tan_b < 0, height / np.maximum(-tan_b, 1e-9), np.inf)
    is_ground = r_ground < r_obj
    r = np.minimum(r_obj, r_ground)  # horizontal range [C, B]
    cos_b = np.cos(elev)[None, :]
    slant = r / cos_b
    wx = WEATHER[weather]
    slant = slant + rng.normal(0, model.range_noise + wx["noise"], slant.shape)
    refl = material_table("lidar_reflectivity")[world.material[seg_obj]]
    inc = np.where(is_ground, np.abs(np.sin(elev))[None, :], cos_obj)
    base = np.where(is_ground, 0.12, refl)
    # numpy's lognormal is exp of its normal, drawn one by one; the same draws, exponentiated
    # in one vector pass
    intensity = base * (0.35 + 0.65 * inc) * np.exp(rng.normal(0, 0.15, r.shape))
    keep = np.isfinite(slant) & (slant < model.max_range) & (slant > model.min_range)
    keep &= rng.random(r.shape) > model.dropout
    if np.isfinite(wx["visibility"]):  # Beer-Lambert two-way extinction, plus droplet echoes
        keep &= rng.random(r.shape) < np.exp(-2 * 3.0 * slant / wx["visibility"] / 2)
        echo = rng.random(r.shape) < wx["clutter"]
        slant = np.where(echo, rng.uniform(0.8, 8.0, r.shape), slant)
        intensity = np.where(echo, rng.uniform(0.01, 0.08, r.shape), intensity)
        is_ground = is_ground & ~echo
        keep |= echo
    ground_z = -height + rng.normal(0, 0.01, r.shape)
    slant, ground_z, intensity, is_ground = (
        slant[keep],
        ground_z[keep],
        intensity[keep],
        is_ground[keep],
    )
    sin_b = np.broadcast_to(np.sin(elev)[None, :], r.shape)[keep]
    rh = slant * np.broadcast_to(cos_b, r.shape)[keep]
    # cos and sin per column, then spread to its points: the same values as per point
    cos_a = np.broadcast_to(np.cos(az)[:, None], r.shape)[keep]
    sin_a = np.broadcast_to(np.sin(az)[:, None], r.shape)[keep]
    pts = np.empty((len(rh), 4), np.float32)  # each column cast to float32 as it is written
    pts[:, 0] = rh * cos_a
    pts[:, 1] = rh * sin_a
    pts[:, 2] = np.where(is_ground, ground_z, slant * sin_b)
    pts[:, 3] = np.clip(intensity, 0, 1) * 255
    return pts
