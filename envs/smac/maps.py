"""The six SMAC maps: compositions, formations, terrain, episode limits (SMAC_REFERENCE §3).

Unit ids follow SMAC: allies sorted by (SC2 unit type, x, y), i.e. by the map's type-bit
order; enemies in creation order (the order the map script lists them). Formations follow
smaclite's rule: a ceil(sqrt(n)) x ceil(sqrt(n)) grid, units edge to edge with 0.05 gaps,
centred on the spawn point; the enemy block is the ally rule mirrored.

Terrain grids are ``walk[x, y]`` bools over 32 x 32 one-unit cells, read from the maps'
``t3CellFlags`` (shared/SMAC_TERRAIN.txt).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np

from envs.smac.units import UNIT_TYPES

MAP_SIZE = 32

# 2c_vs_64zg pathing rows y = 5..20 ('.' walkable); everything else is unpathable.
_RAVINE_ROWS = {
    19: "########................########",
    18: "########................########",
    17: "##............................##",
    16: "##............................##",
    15: "................................",
    14: "................................",
    13: "....########################....",
    12: "....########################....",
    11: "................................",
    10: "................................",
    9: "##............................##",
    8: "##............................##",
    7: "####........................####",
    6: "####........................####",
}
# Cells with a height level (cliff-walkers such as the colossus may stand on any of them).
_RAVINE_LEVEL_ROWS = {
    20: "   LLLLHHHHHHHHHHHHHHHHHHLLLL   ",
    19: "  LLLLLHHHHHHHHHHHHHHHHHHLLLLL  ",
    18: " LLL123HHHHHHHHHHHHHHHHHH321LLL ",
    **{y: "L" * 32 for y in range(8, 18)},
    7: " LLLLLLLLLLLLLLLLLLLLLLLLLLLLLL ",
    6: "  LLLLLLLLLLLLLLLLLLLLLLLLLLLL  ",
    5: "   LLLLLLLLLLLLLLLLLLLLLLLLLL   ",
}


def _grid_from_rows(rows: dict[int, str], walkable: str) -> np.ndarray:
    grid = np.zeros((MAP_SIZE, MAP_SIZE), bool)
    for y, row in rows.items():
        grid[:, y] = [c in walkable for c in row]
    return grid


def terrain(name: str) -> tuple[np.ndarray, np.ndarray]:
    """``(pathable [32, 32], cliff_walkable [32, 32])`` bools indexed ``[x, y]``."""
    if name == "corridor":  # 8m, 25m, MMM2, 1c3s5z: walkable rows y = 8..23
        grid = np.zeros((MAP_SIZE, MAP_SIZE), bool)
        grid[:, 8:24] = True
        return grid, grid
    if name == "open":  # 3s_vs_5z
        grid = np.ones((MAP_SIZE, MAP_SIZE), bool)
        return grid, grid
    if name == "ravine":  # 2c_vs_64zg
        path = _grid_from_rows(_RAVINE_ROWS, ".")
        return path, path | _grid_from_rows(_RAVINE_LEVEL_ROWS, "LH123")
    raise ValueError(f"unknown terrain {name!r}")


@dataclass(frozen=True)
class MapSpec:
    """One SMAC map (SMAC_REFERENCE §3)."""

    name: str
    allies: tuple[str, ...]  # in SMAC ally-id order
    enemies: tuple[str, ...]  # in creation order
    ally_point: tuple[float, float]
    enemy_point: tuple[float, float]
    episode_limit: int
    map_type: str
    type_order: tuple[str, ...]  # type one-hot order; empty = no type bits
    terrain: str
    # Enemy orders at spawn: attack-move to ``attack_point`` or, if None, attack the allies.
    attack_point: tuple[float, float] | None = (9.0, 16.0)

    @property
    def n_agents(self) -> int:
        return len(self.allies)

    @property
    def n_enemies(self) -> int:
        return len(self.enemies)

    @property
    def unit_type_bits(self) -> int:
        return len(self.type_order)

    @property
    def ally_shields(self) -> bool:
        return all(UNIT_TYPES[u].sc2_race == "P" for u in self.allies)

    @property
    def enemy_shields(self) -> bool:
        return all(UNIT_TYPES[u].sc2_race == "P" for u in self.enemies)


def _rep(name: str, n: int) -> tuple[str, ...]:
    return (name,) * n


MAPS: dict[str, MapSpec] = {
    m.name: m
    for m in (
        MapSpec(
            "1c3s5z",
            _rep("colossus", 1) + _rep("stalker", 3) + _rep("zealot", 5),
            _rep("colossus", 1) + _rep("stalker", 3) + _rep("zealot", 5),
            (9.0, 16.0), (23.0, 16.0), 180, "colossi_stalkers_zealots",
            ("colossus", "stalker", "zealot"), "corridor",
        ),
        MapSpec(
            "3s_vs_5z", _rep("stalker", 3), _rep("zealot", 5),
            (9.0, 16.0), (23.0, 16.0), 250, "stalkers", (), "open",
        ),
        MapSpec(
            "MMM2",
            _rep("marauder", 2) + _rep("marine", 7) + _rep("medivac", 1),
            _rep("marine", 8) + _rep("marauder", 3) + _rep("medivac", 1),
            (9.0, 16.0), (23.0, 16.0), 180, "MMM", ("marauder", "marine", "medivac"),
            "corridor",
        ),
        MapSpec(
            "8m", _rep("marine", 8), _rep("marine", 8),
            (9.0, 16.0), (23.0, 16.0), 120, "marines", (), "corridor",
        ),
        MapSpec(
            "2c_vs_64zg", _rep("colossus", 2), _rep("zergling", 64),
            (16.0, 16.0), (16.0, 9.0), 400, "colossus", (), "ravine", attack_point=None,
        ),
        MapSpec(
            "25m", _rep("marine", 25), _rep("marine", 25),
            (9.0, 16.0), (23.0, 16.0), 150, "marines", (), "corridor",
        ),
    )
}  # fmt: skip


def formation(types: tuple[str, ...], point: tuple[float, float], mirror: bool) -> np.ndarray:
    """``[n, 2]`` start positions: smaclite's packed grid centred on ``point``.

    Rows run along x and stack in -y (row-major in unit order); ``mirror`` reflects the
    block through ``point`` (the enemy side).
    """
    n = len(types)
    side = math.ceil(math.sqrt(n))
    gap = 0.05
    radii = np.array([UNIT_TYPES[t].radius for t in types])
    pos = np.zeros((n, 2))
    y, rows = 0.0, [list(range(i, min(i + side, n))) for i in range(0, n, side)]
    for row in rows:
        height = 2 * radii[row].max()
        x = 0.0
        for i in row:
            pos[i] = (x + radii[i], -(y + height / 2))
            x += 2 * radii[i] + gap
        y += height + gap
    pos -= (pos.min(0) + pos.max(0)) / 2  # centre the block
    if mirror:
        pos = -pos
    return (pos + np.asarray(point)).astype(np.float32)


def sort_allies(types: tuple[str, ...], pos: np.ndarray) -> np.ndarray:
    """SMAC's ally order within each type: by (x, y). Returns the permutation."""
    type_rank = {t: i for i, t in enumerate(dict.fromkeys(types))}
    rank = np.array([type_rank[t] for t in types])
    return np.lexsort((pos[:, 1], pos[:, 0], rank))


@cache
def next_hop_table(terrain_name: str) -> np.ndarray:
    """``[1024, 1024] int16``: the next cell from cell ``s`` on a shortest walkable path to
    cell ``g`` (cell index ``x * 32 + y``; ``-1`` where unreachable), for ground pathing on
    non-convex maps. Goals in unwalkable cells are first moved to the nearest walkable cell.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import shortest_path

    walk, _ = terrain(terrain_name)
    n = MAP_SIZE
    idx = np.arange(n * n).reshape(n, n)
    rows, cols, costs = [], [], []
    for dx, dy in ((1, 0), (0, 1), (1, 1), (1, -1)):
        for x in range(n):
            for y in range(n):
                x2, y2 = x + dx, y + dy
                if not (0 <= x2 < n and 0 <= y2 < n) or not (walk[x, y] and walk[x2, y2]):
                    continue
                if dx and dy and not (walk[x2, y] and walk[x, y2]):
                    continue  # no corner cutting
                rows.append(idx[x, y])
                cols.append(idx[x2, y2])
                costs.append(math.hypot(dx, dy))
    graph = coo_matrix((costs, (rows, cols)), shape=(n * n, n * n)).tocsr()
    _, pred = shortest_path(graph, directed=False, return_predecessors=True)
    hop = pred.T.astype(np.int16)  # pred[g, s] = the step from s toward g
    hop[hop < 0] = -1
    # Unwalkable goal cells: use the nearest walkable cell's column.
    cells = np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), -1).reshape(-1, 2)
    walk_flat = walk.reshape(-1)
    walk_cells = cells[walk_flat]
    d = np.linalg.norm(cells[:, None, :] - walk_cells[None, :, :], axis=-1)
    nearest = np.flatnonzero(walk_flat)[d.argmin(1)]
    hop = hop[:, nearest]
    # Already in the goal cell (or its stand-in): no hop, move straight.
    hop[np.arange(n * n)[:, None] == nearest[None, :]] = -1
    return hop
