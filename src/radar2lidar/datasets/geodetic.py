"""WGS84 latitude / longitude <-> a local east-north-up plane, for GNSS fixes (NavSatFix).

Through Earth-centred coordinates, so the plane is exact at its origin and its horizontal error
stays below a centimetre over tens of kilometres (an equirectangular shortcut is metres off at
5 km away from the origin's latitude). Angles are degrees, lengths metres.
"""

from __future__ import annotations

import numpy as np

WGS84_A = 6_378_137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


def _ecef(lat: np.ndarray, lon: np.ndarray, alt: np.ndarray) -> np.ndarray:
    lat, lon = np.radians(lat), np.radians(lon)
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
    return np.stack(
        [
            (n + alt) * np.cos(lat) * np.cos(lon),
            (n + alt) * np.cos(lat) * np.sin(lon),
            (n * (1.0 - WGS84_E2) + alt) * np.sin(lat),
        ],
        axis=-1,
    )


def _enu_axes(lat0: float, lon0: float) -> np.ndarray:
    """Rows: the east, north and up unit vectors at (lat0, lon0), in Earth-centred axes."""
    la, lo = np.radians(lat0), np.radians(lon0)
    return np.array(
        [
            [-np.sin(lo), np.cos(lo), 0.0],
            [-np.sin(la) * np.cos(lo), -np.sin(la) * np.sin(lo), np.cos(la)],
            [np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)],
        ]
    )


def to_enu(lat, lon, alt, origin: tuple[float, float, float]) -> np.ndarray:
    """[N, 3] east, north, up of fixes relative to `origin` (lat, lon, alt)."""
    lat, lon, alt = (np.asarray(v, np.float64) for v in (lat, lon, alt))
    d = _ecef(lat, lon, alt) - _ecef(*(np.float64(v) for v in origin))
    return d @ _enu_axes(origin[0], origin[1]).T


def from_enu(enu: np.ndarray, origin: tuple[float, float, float]) -> np.ndarray:
    """[N, 3] latitude, longitude, altitude of east-north-up points: the inverse of `to_enu`
    (latitude by fixed-point iteration, converged to 1e-12 rad in a few steps)."""
    p = np.asarray(enu, np.float64) @ _enu_axes(origin[0], origin[1])
    x, y, z = (p + _ecef(*(np.float64(v) for v in origin))).T
    lon = np.arctan2(y, x)
    r = np.hypot(x, y)
    lat = np.arctan2(z, r * (1.0 - WGS84_E2))
    for _ in range(6):
        n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
        alt = r / np.cos(lat) - n
        lat = np.arctan2(z, r * (1.0 - WGS84_E2 * n / (n + alt)))
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
    alt = r / np.cos(lat) - n
    return np.column_stack([np.degrees(lat), np.degrees(lon), alt])
