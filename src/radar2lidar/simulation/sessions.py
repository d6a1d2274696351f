"""Per-"day" changes between sessions of one world, and the actors that move during a drive.

Session 0 is the reference day. Later days move, add and remove parked cars, change the
vegetation (canopy size, hedge height, a few trees felled or planted), drive another lane offset
and speed profile, and may bring fog or rain, which degrade only the lidar.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from radar2lidar.simulation.town import Town, Tree
from radar2lidar.simulation.world import (
    Material,
    World,
    WorldBuilder,
    circle,
    circles,
    rectangle,
    rectangles,
)


@dataclass(frozen=True)
class SessionSpec:
    index: int
    lane_offset: float  # metres right of the centre line
    speed: float  # mean speed, m/s
    canopy_scale: float
    weather: str  # clear / fog / rain (lidar only)
    seed: int

    def describe(self) -> dict:
        return asdict(self)


def session_specs(
    n: int, seed: int, speed: float, weather: str, weather_from: int
) -> list[SessionSpec]:
    rng = np.random.default_rng([seed, 7100])
    specs = []
    for s in range(n):
        specs.append(
            SessionSpec(
                index=s,
                lane_offset=float(3.0 if s == 0 else rng.uniform(2.2, 3.8)),
                speed=float(speed if s == 0 else speed * rng.uniform(0.85, 1.15)),
                canopy_scale=float(1.0 if s == 0 else rng.uniform(0.8, 1.1)),
                weather=weather if s >= weather_from else "clear",
                seed=int(rng.integers(0, 2**31 - 1)),
            )
        )
    return specs


def _tree_polys(wb: WorldBuilder, t: Tree, scale: float) -> None:
    wb.polygon(circle(t.x, t.y, t.trunk, 6), 0.0, min(2.8, t.top), Material.POLE)
    wb.polygon(circle(t.x, t.y, t.canopy * scale, 8), 2.2, t.top, Material.VEGETATION)


def session_world(town: Town, spec: SessionSpec, parking_density: float) -> World:
    """The static town plus this day's parked cars and vegetation."""
    rng = np.random.default_rng([spec.seed, 7101])
    base = np.random.default_rng([0, 7102])  # the "usual" parking pattern shared by all days
    wb = WorldBuilder()
    keep = np.ones(len(town.trees), bool)
    if spec.index > 0:
        keep = rng.random(len(town.trees)) > 0.05
    for t, k in zip(town.trees, keep, strict=True):
        if k:
            _tree_polys(wb, t, spec.canopy_scale * (1 + 0.05 * rng.normal()))
    for cx, cy, length, width, yaw, h in town.hedges:
        hh = h if spec.index == 0 else h * rng.uniform(0.75, 1.15)
        wb.polygon(rectangle(cx, cy, length, width, yaw), 0.0, hh, Material.VEGETATION)
    usual = base.random(len(town.parking)) < parking_density
    change = rng.random(len(town.parking)) < (0.0 if spec.index == 0 else 0.45)
    occupied = np.where(change, rng.random(len(town.parking)) < parking_density, usual)
    for (cx, cy, yaw), occ in zip(town.parking, occupied, strict=True):
        if occ:
            shift = rng.uniform(-1.0, 1.0) if spec.index else 0.0
            length = rng.uniform(3.8, 5.2)
            wb.polygon(
                rectangle(
                    cx + shift * np.cos(yaw),
                    cy + shift * np.sin(yaw),
                    length,
                    rng.uniform(1.7, 2.0),
                    yaw + rng.normal(0, 0.03),
                ),
                0.2,
                rng.uniform(1.4, 1.9),
                Material.CAR,
            )
    return World.concat([town.static, wb.build()])


@dataclass
class Actors:
    """Vehicles and pedestrians moving along streets and sidewalks at constant speeds."""

    start: np.ndarray  # [A, 2]
    direction: np.ndarray  # [A, 2] unit
    length: np.ndarray  # [A] path length before wrapping
    speed: np.ndarray  # [A]
    offset: np.ndarray  # [A] phase along the path, metres
    size: np.ndarray  # [A, 2] length, width
    height: np.ndarray  # [A]
    is_car: np.ndarray  # [A] bool

    def world_at(self, t_s: float) -> World:
        """The actors at `t_s`: the cars' boxes, then the people's pentagons."""
        s = (self.offset + self.speed * t_s) % self.length
        pos = self.start + self.direction * s[:, None]
        car, person = self.is_car, ~self.is_car
        yaw = np.arctan2(self.direction[car, 1], self.direction[car, 0])
        boxes = rectangles(pos[car, 0], pos[car, 1], self.size[car, 0], self.size[car, 1], yaw)
        bodies = circles(pos[person, 0], pos[person, 1], self.size[person, 1] / 2, 5)
        wb = WorldBuilder()
        wb.polygons(boxes, 0.2, self.height[car], Material.CAR)
        wb.polygons(bodies, 0.0, self.height[person], Material.PERSON)
        return wb.build()


def town_actors(
    town: Town, spec: SessionSpec, cars_per_km: float = 8.0, people_per_km: float = 15.0
) -> Actors:
    rng = np.random.default_rng([spec.seed, 7103])
    km = town.street_length / 1000
    rows = []
    n_cars = rng.poisson(cars_per_km * km)
    for _ in range(n_cars):
        e = town.edges[rng.integers(len(town.edges))]
        a, b = town.junctions[e[0]], town.junctions[e[1]]
        if rng.random() < 0.5:
            a, b = b, a
        d = (b - a) / np.linalg.norm(b - a)
        lane = np.array([d[1], -d[0]]) * rng.uniform(2.5, 3.5)  # right-hand lane
        rows.append(
            (
                a + lane,
                d,
                np.linalg.norm(b - a),
                rng.uniform(4, 12),
                rng.uniform(3.8, 5.0),
                rng.uniform(1.7, 2.0),
                rng.uniform(1.4, 2.8),
                True,
            )
        )
    for _ in range(rng.poisson(people_per_km * km)):
        w = town.sidewalks[rng.integers(len(town.sidewalks))]
        a, b = w[:2], w[2:]
        if rng.random() < 0.5:
            a, b = b, a
        d = (b - a) / np.linalg.norm(b - a)
        rows.append(
            (
                a,
                d,
                np.linalg.norm(b - a),
                rng.uniform(0.8, 1.6),
                0.5,
                0.5,
                rng.uniform(1.5, 1.9),
                False,
            )
        )
    if not rows:
        z = np.zeros((0, 2))
        return Actors(
            z, z, np.zeros(0), np.zeros(0), np.zeros(0), z, np.zeros(0), np.zeros(0, bool)
        )
    cols = list(zip(*rows, strict=True))
    length = np.array(cols[2])
    return Actors(
        start=np.array(cols[0]),
        direction=np.array(cols[1]),
        length=length,
        speed=np.array(cols[3]),
        offset=rng.uniform(0, 1, len(rows)) * length,
        size=np.column_stack([cols[4], cols[5]]),
        height=np.array(cols[6]),
        is_car=np.array(cols[7], bool),
    )
