"""A seeded procedural town: a road grid with jittered blocks, lots with buildings, fences,
hedges and trees, street furniture, parking slots, and a route that revisits its streets.

Towns come in kinds (`TOWN_KINDS`: grid, old town, suburb, industrial estate, campus) that differ
in block size, street width, lot width, building share, height and depth, trees and parking, so
that a model trained on several kinds sees more than one street layout.

The grid is sized from the route length so a route of any length revisits most streets, often
in the opposite direction (a random walk without U-turns on a small grid does that naturally).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from radar2lidar.simulation.world import Material, World, WorldBuilder, circle, rectangle


@dataclass(frozen=True)
class TownParams:
    block_size: float = 110.0  # mean block side, metres
    block_jitter: float = 0.3  # relative spread of block sides
    road_half_width: float = 6.0
    sidewalk: float = 3.5
    building_share: float = 0.6  # share of lots with a building
    building_height: tuple[float, float] = (4.0, 28.0)
    building_depth: tuple[float, float] = (8.0, 20.0)
    lot_width: tuple[float, float] = (10.0, 30.0)
    tree_street_share: float = 0.6  # share of street sides lined with trees
    tree_spacing: tuple[float, float] = (7.0, 14.0)
    pole_spacing: tuple[float, float] = (18.0, 40.0)
    furniture_spacing: tuple[float, float] = (3.0, 12.0)  # street clutter along each side
    parking_density: float = 0.45  # share of curb slots with a parked car
    park_share: float = 0.15  # share of blocks that are parks (trees and hedges, no buildings)
    removed_road_share: float = 0.1  # share of grid streets removed (keeps the net connected)


TOWN_KINDS: dict[str, TownParams] = {
    "grid": TownParams(),
    # small irregular blocks, narrow streets, terraces of narrow lots, few street trees
    "old_town": TownParams(
        block_size=70.0, block_jitter=0.45, road_half_width=4.0, sidewalk=2.0,
        building_share=0.75, building_height=(6.0, 20.0), lot_width=(6.0, 14.0),
        tree_street_share=0.2, parking_density=0.3, park_share=0.05, removed_road_share=0.2,
    ),
    # large blocks of low detached houses in hedged gardens, tree-lined streets
    "suburb": TownParams(
        block_size=140.0, road_half_width=5.0, building_share=0.35,
        building_height=(3.0, 9.0), building_depth=(8.0, 14.0), lot_width=(14.0, 26.0),
        tree_street_share=0.9, tree_spacing=(5.0, 10.0), parking_density=0.3, park_share=0.05,
    ),
    # wide roads, long deep sheds, sparse trees and clutter, many parked vehicles
    "industrial": TownParams(
        block_size=160.0, block_jitter=0.2, road_half_width=7.5, sidewalk=2.0,
        building_share=0.7, building_height=(6.0, 16.0), building_depth=(20.0, 50.0),
        lot_width=(30.0, 60.0), tree_street_share=0.2, furniture_spacing=(8.0, 25.0),
        parking_density=0.6, park_share=0.05,
    ),
    # tall separate buildings among lawns and trees
    "campus": TownParams(
        block_size=130.0, road_half_width=5.0, building_share=0.45,
        building_height=(8.0, 24.0), building_depth=(15.0, 35.0), lot_width=(25.0, 45.0),
        tree_street_share=0.8, park_share=0.15,
    ),
}  # fmt: skip


def town_params(kind: str, seed: int) -> TownParams:
    """The kind's parameters; 'mixed' cycles through the kinds with the seed."""
    kinds = list(TOWN_KINDS)
    return TOWN_KINDS[kinds[seed % len(kinds)] if kind == "mixed" else kind]


@dataclass
class Tree:
    x: float
    y: float
    trunk: float
    canopy: float
    top: float


@dataclass
class Town:
    """The static town plus what sessions vary: parking slots, trees, hedges and the road net."""

    params: TownParams
    static: World  # buildings, walls, fences, poles, signs
    trees: list[Tree]
    hedges: np.ndarray  # [K, 6]: cx, cy, length, width, yaw, height
    parking: np.ndarray  # [P, 3]: cx, cy, yaw of each curb slot
    junctions: np.ndarray  # [J, 2]
    edges: np.ndarray  # [E, 2] junction indices of each street
    sidewalks: np.ndarray  # [E2, 4]: x0, y0, x1, y1 sidewalk lines for pedestrians
    extra: dict = field(default_factory=dict)

    def describe(self) -> dict:
        lo, hi = self.static.bounds if len(self.static) else (np.zeros(2), np.zeros(2))
        return {
            "params": asdict(self.params),
            "junctions": len(self.junctions),
            "streets": len(self.edges),
            "street_length_m": float(self.street_length),
            "static_segments": len(self.static),
            "trees": len(self.trees),
            "hedges": len(self.hedges),
            "parking_slots": len(self.parking),
            "bounds_m": [lo.tolist(), hi.tolist()],
        }

    @property
    def street_length(self) -> float:
        d = self.junctions[self.edges[:, 1]] - self.junctions[self.edges[:, 0]]
        return float(np.linalg.norm(d, axis=1).sum())


def grid_size(route_length: float, block: float) -> int:
    """Junctions per side so the streets total about half the route (many revisits)."""
    n = 3
    while 2 * n * (n - 1) * block < 0.5 * route_length:
        n += 1
    return n


def _connected(n_nodes: int, edges: list[tuple[int, int]]) -> bool:
    adj: dict[int, list[int]] = {i: [] for i in range(n_nodes)}
    for a, b in edges:
        adj[a].append(b)
        adj[b].append(a)
    seen, stack = {0}, [0]
    while stack:
        for m in adj[stack.pop()]:
            if m not in seen:
                seen.add(m)
                stack.append(m)
    return len(seen) == n_nodes and all(len(v) >= 2 for v in adj.values())


def _grid(
    rng: np.random.Generator, n: int, p: TownParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    sides = lambda: np.concatenate(  # noqa: E731
        [[0.0], np.cumsum(p.block_size * (1 + p.block_jitter * rng.uniform(-1, 1, n - 1)))]
    )
    xs, ys = sides(), sides()
    xs -= xs.mean()
    ys -= ys.mean()
    junctions = np.array([[x, y] for x in xs for y in ys])
    idx = lambda i, j: i * n + j  # noqa: E731
    edges = [(idx(i, j), idx(i + 1, j)) for i in range(n - 1) for j in range(n)]
    edges += [(idx(i, j), idx(i, j + 1)) for i in range(n) for j in range(n - 1)]
    for e in rng.permutation(len(edges))[: int(p.removed_road_share * len(edges))]:
        trial = [x for x in edges if x != edges[e]] if e < len(edges) else edges
        if _connected(n * n, trial):
            edges = trial
    return xs, ys, junctions, np.array(edges, np.int64)


def _lots_along(
    rng: np.random.Generator,
    wb: WorldBuilder,
    trees: list[Tree],
    hedges: list,
    p: TownParams,
    start: np.ndarray,
    end: np.ndarray,
    inward: np.ndarray,
    max_depth: float,
) -> None:
    """Fill one block side with lots: buildings, fenced yards, hedged gardens or gaps."""
    along = end - start
    length = float(np.linalg.norm(along))
    u = along / length
    yaw = float(np.arctan2(u[1], u[0]))
    s = 0.0
    while s < length - 6.0:
        w = min(rng.uniform(*p.lot_width), length - s)
        mid = start + u * (s + w / 2)
        shares = np.array([p.building_share, 0.1, 0.15, max(0.0, 0.75 - p.building_share)])
        kind = rng.choice(4, p=shares / shares.sum())
        if kind == 0:  # building
            depth = min(rng.uniform(*p.building_depth), max_depth)
            setback = rng.uniform(0, 3)
            c = mid + inward * (setback + depth / 2)
            lo, hi = p.building_height
            h = float(np.clip(rng.lognormal(np.log(10), 0.45), lo, hi))
            wb.polygon(
                rectangle(*c, w - rng.uniform(0.5, 3), depth, yaw), 0.0, h, Material.BUILDING
            )
        elif kind == 1:  # fence or wall on the lot line, trees behind
            c = mid + inward * 0.3
            wall = rng.random() < 0.4
            wb.polygon(
                rectangle(*c, w, 0.25 if wall else 0.08, yaw),
                0.0,
                rng.uniform(1.8, 2.8) if wall else rng.uniform(1.2, 2.0),
                Material.WALL,
            )
            for _ in range(rng.integers(0, 3)):
                q = (
                    mid
                    + u * rng.uniform(-w / 2, w / 2)
                    + inward * rng.uniform(3, max(4, max_depth - 3))
                )
                trees.append(_tree(rng, q))
        elif kind == 2:  # hedge with a garden tree
            c = mid + inward * 0.6
            hedges.append([*c, w - 1.0, rng.uniform(0.8, 1.5), yaw, rng.uniform(1.0, 2.2)])
            if rng.random() < 0.6:
                trees.append(_tree(rng, mid + inward * rng.uniform(4, max(5, max_depth - 2))))
        s += w


def _tree(rng: np.random.Generator, xy: np.ndarray) -> Tree:
    canopy = rng.uniform(1.5, 3.5)
    return Tree(
        float(xy[0]),
        float(xy[1]),
        rng.uniform(0.15, 0.35),
        canopy,
        canopy * rng.uniform(1.6, 2.6) + 2.0,
    )


def generate_town(seed: int, route_length: float, params: TownParams | None = None) -> Town:
    """Build a deterministic town for `seed` big enough for a route of `route_length` metres."""
    p = params or TownParams()
    rng = np.random.default_rng([seed, 7001])
    n = grid_size(route_length, p.block_size)
    xs, ys, junctions, edges = _grid(rng, n, p)
    wb = WorldBuilder()
    trees: list[Tree] = []
    hedges: list = []
    margin = p.road_half_width + p.sidewalk
    outer = 45.0
    bx = np.concatenate([[xs[0] - outer - margin], xs, [xs[-1] + outer + margin]])
    by = np.concatenate([[ys[0] - outer - margin], ys, [ys[-1] + outer + margin]])
    for i in range(len(bx) - 1):
        for j in range(len(by) - 1):
            x0, x1 = bx[i] + margin, bx[i + 1] - margin
            y0, y1 = by[j] + margin, by[j + 1] - margin
            if x1 - x0 < 10 or y1 - y0 < 10:
                continue
            depth = min(x1 - x0, y1 - y0) / 2
            inner = 0 < i < len(bx) - 2 and 0 < j < len(by) - 2
            if inner and rng.random() < p.park_share:
                for _ in range(int((x1 - x0) * (y1 - y0) / 250)):
                    trees.append(_tree(rng, rng.uniform([x0 + 2, y0 + 2], [x1 - 2, y1 - 2])))
                continue
            corners = [np.array(c) for c in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))]
            for k in range(4):
                a, b = corners[k], corners[(k + 1) % 4]
                inward = np.array([-(b - a)[1], (b - a)[0]]) / np.linalg.norm(b - a)
                _lots_along(rng, wb, trees, hedges, p, a, b, inward, depth)
    parking, walks = [], []
    clear = p.road_half_width + p.sidewalk + 1.0  # keep junctions free of street furniture
    for ea, eb in edges:
        a, b = junctions[ea], junctions[eb]
        d = b - a
        length = float(np.linalg.norm(d))
        u = d / length
        nrm = np.array([-u[1], u[0]])
        yaw = float(np.arctan2(u[1], u[0]))
        for side in (-1.0, 1.0):
            walks.append(
                [
                    *(a + side * nrm * (p.road_half_width + 1.5)),
                    *(b + side * nrm * (p.road_half_width + 1.5)),
                ]
            )
            s = clear + rng.uniform(0, 15)
            while s < length - clear:  # poles and signs at the curb
                q = a + u * s + side * nrm * (p.road_half_width + 0.4)
                r = rng.uniform(0.06, 0.15)
                wb.polygon(circle(*q, r, 6), 0.0, rng.uniform(4, 9), Material.POLE)
                if rng.random() < 0.25:
                    wb.polygon(
                        rectangle(*(q + side * nrm * 0.05), 0.7, 0.05, yaw + np.pi / 2),
                        1.8,
                        2.6,
                        Material.WALL,
                    )
                s += rng.uniform(*p.pole_spacing)
            s = clear + rng.uniform(0, 5)
            while (
                s < length - clear
            ):  # bollards, bins, bike racks, cabinets: clutter for both sensors
                q = a + u * s + side * nrm * (p.road_half_width + rng.uniform(0.3, 3.2))
                kind = rng.integers(4)
                if kind == 0:
                    wb.polygon(circle(*q, 0.1, 6), 0.0, 1.0, Material.POLE)
                elif kind == 1:
                    wb.polygon(
                        rectangle(*q, 0.6, 0.6, yaw + rng.normal(0, 0.3)), 0.0, 1.2, Material.WALL
                    )
                elif kind == 2:
                    wb.polygon(rectangle(*q, 1.6, 0.05, yaw + np.pi / 2), 0.0, 0.9, Material.WALL)
                else:
                    wb.polygon(
                        rectangle(*q, 0.9, 0.5, yaw), 0.0, 1.5, Material.CAR
                    )  # metal cabinet
                s += rng.uniform(*p.furniture_spacing)
            if rng.random() < p.tree_street_share:
                s = clear + rng.uniform(0, 7)
                while s < length - clear:
                    q = a + u * s + side * nrm * (p.road_half_width + 2.2)
                    trees.append(_tree(rng, q))
                    s += rng.uniform(*p.tree_spacing)
            s = 14.0
            while s < length - 14:
                q = a + u * s + side * nrm * (p.road_half_width - 1.1)
                parking.append([*q, yaw])
                s += 6.0
    return Town(
        params=p,
        static=wb.build(),
        trees=trees,
        hedges=np.array(hedges, np.float64).reshape(-1, 6),
        parking=np.array(parking, np.float64).reshape(-1, 3),
        junctions=junctions,
        edges=edges,
        sidewalks=np.array(walks, np.float64).reshape(-1, 4),
        extra={"grid": n},
    )


def random_route(town: Town, length: float, seed: int) -> np.ndarray:
    """Junction positions [K, 2] of a walk without U-turns at least `length` metres long."""
    rng = np.random.default_rng([seed, 7002])
    adj: dict[int, list[int]] = {i: [] for i in range(len(town.junctions))}
    for a, b in town.edges.tolist():
        adj[a].append(b)
        adj[b].append(a)
    visits: dict[tuple[int, int], int] = {}
    start = int(rng.choice([k for k, v in adj.items() if len(v) >= 3] or list(adj)))
    path, prev, total = [start], -1, 0.0
    while total < length:
        cur = path[-1]
        options = [m for m in adj[cur] if m != prev] or adj[cur]
        # Prefer streets driven less often in this direction, so the route covers the town
        # and comes back along streets it used, often the other way round.
        w = np.array([1.0 / (1 + visits.get((cur, m), 0)) ** 2 for m in options])
        nxt = int(rng.choice(options, p=w / w.sum()))
        visits[(cur, nxt)] = visits.get((cur, nxt), 0) + 1
        total += float(np.linalg.norm(town.junctions[nxt] - town.junctions[cur]))
        prev = cur
        path.append(nxt)
    return town.junctions[path]
