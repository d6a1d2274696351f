"""The 2.5-D world: extruded polygons with heights and a material, stored as one segment soup.

Both sensors cast 2-D rays against the same segments, so radar and lidar are geometrically
consistent by construction; they differ only in how each material answers them (radar partly
penetrates vegetation and fences and sees behind first surfaces, lidar stops at the first one).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from radar2lidar.simulation.segment_grid import SegmentGrid

INDEX_MIN_SEGMENTS = 20_000  # below this (a procedural town), testing every segment is cheaper


class Material(IntEnum):
    BUILDING = 0
    WALL = 1  # walls and fences
    POLE = 2  # poles, sign posts, tree trunks
    VEGETATION = 3  # canopies and hedges: solid to lidar, partly transparent to radar
    CAR = 4
    PERSON = 5


@dataclass(frozen=True)
class MaterialProps:
    """How one material answers each sensor."""

    radar_reflectivity: float  # diffuse (Lambertian) backscatter, relative
    radar_transmission: float  # one-way power fraction passing through a face
    radar_specular_gain: float  # extra mirror-like return at normal incidence (flat faces)
    radar_specular: float  # exponent on cos(incidence): width of the specular lobe
    radar_volume: float  # metres of volume scattering trailing behind the face (> 1: volume)
    lidar_reflectivity: float  # lidar intensity in [0, 1]


MATERIALS: dict[Material, MaterialProps] = {
    # Radar figures are relative power (calibrated against real Oxford scans, see realism.py):
    # facades and car bodies are strong, poles and street furniture moderate, foliage weak.
    Material.BUILDING: MaterialProps(4000.0, 0.01, 60000.0, 20.0, 0.6, 0.35),
    Material.WALL: MaterialProps(300.0, 0.35, 1000.0, 20.0, 0.2, 0.45),
    Material.POLE: MaterialProps(1.0, 0.7, 0.0, 1.0, 0.0, 0.6),
    Material.VEGETATION: MaterialProps(0.001, 0.7, 0.0, 1.0, 2.5, 0.25),
    Material.CAR: MaterialProps(1000.0, 0.15, 15000.0, 20.0, 0.3, 0.5),
    Material.PERSON: MaterialProps(0.08, 0.6, 0.0, 1.0, 0.0, 0.3),
}


def material_table(column: str) -> np.ndarray:
    """One property of every material as a float32 lookup array indexed by Material."""
    return np.array(
        [getattr(MATERIALS[Material(i)], column) for i in range(len(Material))], np.float32
    )


def rectangles(cx, cy, length, width, yaw) -> np.ndarray:
    """Corners [N, 4, 2] of rectangles centred at (cx, cy), each one's length along its yaw."""
    cx, cy, length, width, yaw = np.broadcast_arrays(
        *map(np.atleast_1d, (cx, cy, length, width, yaw))
    )
    c, s = np.cos(yaw), np.sin(yaw)
    half = (
        np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], np.float64)
        * np.stack([length / 2, width / 2], axis=-1)[:, None, :]
    )
    rot_t = np.stack([np.stack([c, s], axis=-1), np.stack([-s, c], axis=-1)], axis=1)
    return half @ rot_t + np.stack([cx, cy], axis=-1)[:, None, :]


def rectangle(cx: float, cy: float, length: float, width: float, yaw: float = 0.0) -> np.ndarray:
    """Corners [4, 2] of a rectangle centred at (cx, cy), its length along `yaw`."""
    return rectangles(cx, cy, length, width, yaw)[0]


def circles(cx, cy, radius, sides: int = 8) -> np.ndarray:
    """Corners [N, sides, 2] of regular polygons round (cx, cy)."""
    cx, cy, radius = np.broadcast_arrays(*map(np.atleast_1d, (cx, cy, radius)))
    a = np.arange(sides) * (2 * np.pi / sides)
    x = cx[:, None] + radius[:, None] * np.cos(a)
    return np.stack([x, cy[:, None] + radius[:, None] * np.sin(a)], axis=-1)


def circle(cx: float, cy: float, radius: float, sides: int = 8) -> np.ndarray:
    return circles(cx, cy, radius, sides)[0]


@dataclass
class World:
    """Segments with per-segment height span and material; `obj` groups a polygon's faces."""

    a: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # float64 [S, 2]
    b: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # float64 [S, 2]
    z0: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    z1: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    material: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))
    obj: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    # built on first use; covers the first `_grid.n_segments` segments (the static world of a
    # scene, whose moving actors come after it and are always cast against)
    _grid: SegmentGrid | None = field(default=None, repr=False, compare=False)
    # the world whose segments lead this one's with their ids (the static world of a scene)
    _base: World | None = field(default=None, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.a)

    def grid(self) -> SegmentGrid | None:
        """The segment grid of a large world (None for a small one), built once."""
        if self._grid is None and len(self) >= INDEX_MIN_SEGMENTS:
            self._grid = SegmentGrid.build(self.a, self.b)
        return self._grid

    @property
    def base(self) -> World:
        """The world whose segments lead this one's with the same ids (itself, or the first
        world of a `concat`): per-segment tables of the base serve every scene built on it."""
        return self._base or self

    def near(self, xy: tuple[float, float], radius: float) -> np.ndarray | None:
        """Ascending ids of a superset of the segments within `radius` of `xy`; None: all."""
        grid = self.grid()
        if grid is None:
            return None
        ids = grid.near(xy[0], xy[1], radius)
        if grid.n_segments < len(self):
            ids = np.concatenate([ids, np.arange(grid.n_segments, len(self))])
        return ids

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        pts = np.concatenate([self.a, self.b])
        return pts.min(axis=0), pts.max(axis=0)

    @staticmethod
    def concat(worlds: list[World]) -> World:
        worlds = [w for w in worlds if len(w)]
        if not worlds:
            return World()
        offsets = np.cumsum([0] + [int(w.obj.max()) + 1 for w in worlds[:-1]])
        grid = worlds[0].grid()  # the first world's segments keep their ids, and so its grid
        base = worlds[0].base
        return World(
            np.concatenate([w.a for w in worlds]),
            np.concatenate([w.b for w in worlds]),
            np.concatenate([w.z0 for w in worlds]),
            np.concatenate([w.z1 for w in worlds]),
            np.concatenate([w.material for w in worlds]),
            np.concatenate([w.obj + o for w, o in zip(worlds, offsets, strict=True)]),
            _grid=grid,
            _base=base,
        )


class WorldBuilder:
    """Accumulates closed polygons and open segments, then packs them into a World."""

    def __init__(self) -> None:
        self._a: list[np.ndarray] = []
        self._b: list[np.ndarray] = []
        self._attr: list[tuple[int, float, float, int]] = []
        self._n_obj = 0

    def polygon(self, corners: np.ndarray, z0: float, z1: float, material: Material) -> None:
        corners = np.asarray(corners, np.float64)
        self._a.append(corners)
        self._b.append(np.roll(corners, -1, axis=0))
        self._attr.append((len(corners), z0, z1, int(material)))
        self._n_obj += 1

    def polygons(
        self, corners: np.ndarray, z0: np.ndarray, z1: np.ndarray, material: Material
    ) -> None:
        """Many polygons [N, k, 2] of one material at once, as `polygon` adds each."""
        corners = np.asarray(corners, np.float64)
        z0, z1 = np.broadcast_to(z0, len(corners)), np.broadcast_to(z1, len(corners))
        self._a.extend(corners)
        self._b.extend(np.roll(corners, -1, axis=1))
        k = corners.shape[1]
        self._attr.extend((k, lo, hi, int(material)) for lo, hi in zip(z0, z1, strict=True))
        self._n_obj += len(corners)

    def segments(
        self,
        a: np.ndarray,
        b: np.ndarray,
        z0: np.ndarray,
        z1: np.ndarray,
        material: np.ndarray,
        obj: np.ndarray,
    ) -> World:
        """Pack raw segment arrays (used by the occupancy-map world) without per-polygon calls."""
        return World(
            np.asarray(a, np.float64),
            np.asarray(b, np.float64),
            np.asarray(z0, np.float32),
            np.asarray(z1, np.float32),
            np.asarray(material, np.int8),
            np.asarray(obj, np.int32),
        )

    def build(self) -> World:
        if not self._a:
            return World()
        n = np.array([t[0] for t in self._attr])
        rep = lambda col, dt: np.repeat(np.array([t[col] for t in self._attr], dt), n)  # noqa: E731
        return World(
            np.concatenate(self._a),
            np.concatenate(self._b),
            rep(1, np.float32),
            rep(2, np.float32),
            rep(3, np.int8),
            np.repeat(np.arange(len(n), dtype=np.int32), n),
        )
