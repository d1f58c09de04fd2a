"""The SMAC-style world's data: unit state (:class:`World`), a map's static constants
(:class:`Sim`) and the terrain tests they need.

Both :mod:`envs.smac.simulation` (the tick) and :mod:`envs.smac.ai` (the scripted enemy)
build on these, so neither imports the other for its types.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs.smac import units as U
from envs.smac.maps import MAP_SIZE, MapSpec, next_hop_table, terrain

Array = jax.Array

TICKS_PER_STEP = 8  # SMAC's step_mul
DT = 1.0 / 16.0  # game-s per tick

ORDER_STOP, ORDER_MOVE, ORDER_ATTACK, ORDER_ATTACK_MOVE = 0, 1, 2, 3


@struct.dataclass
class World:
    """Every unit's dynamic state; arrays are ``[U]`` (``pos``, ``dest``: ``[U, 2]``)."""

    pos: Array
    health: Array
    shield: Array
    energy: Array
    cooldown: Array  # game-s of weapon cooldown left (counted down before each tick's check)
    since_damage: Array  # game-s since the unit last took damage (shield regen delay)
    order: Array  # int32, ORDER_*
    target: Array  # int32 unit index, -1 for none
    dest: Array  # move / attack-move destination
    healing: Array  # bool: healed on the previous tick (no 5-energy start cost)

    @property
    def alive(self) -> Array:
        return self.health > 0


@dataclass(frozen=True)
class Sim:
    """Static (numpy) constants of one map's simulation."""

    spec: MapSpec
    roster: U.Roster
    damage: np.ndarray  # [U, U] per-hit damage
    can_target: np.ndarray  # [U, U]
    can_heal: np.ndarray  # [U, U] healer -> friendly biological unit
    grids: np.ndarray  # [3, 32, 32] walkable cells per collision layer
    path_grid: np.ndarray  # [32, 32] SMAC's pathing grid (move availability)
    next_hop: np.ndarray | None  # [1024, 1024] ground paths on non-convex maps
    line_units: np.ndarray  # indices of the line-damage (colossus) units

    @property
    def n_units(self) -> int:
        return self.roster.n_units

    def walk_fn(self) -> Callable[[Array], Array]:
        """``pos [U, 2] -> [U] bool`` walkable test: a box test where every layer's walkable
        cells form a rectangle (all maps but 2c_vs_64zg), else a grid lookup."""
        boxes = [as_box(g) for g in self.grids]
        layer = self.roster.layer
        if all(b is not None for b in boxes):
            lo = np.array([boxes[k][0] for k in layer], np.float32)
            hi = np.array([boxes[k][1] for k in layer], np.float32)
            return lambda pos: in_boxes(jnp.asarray(lo), jnp.asarray(hi), pos)
        grids, lay = jnp.asarray(self.grids), jnp.asarray(layer)
        return lambda pos: walkable(grids, lay, pos)


def as_box(grid: np.ndarray) -> tuple[tuple[int, int], tuple[int, int]] | None:
    """``((x0, y0), (x1, y1))`` if the walkable cells are exactly that rectangle."""
    xs, ys = np.nonzero(grid)
    if len(xs) == 0:
        return None
    x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    return (
        ((x0, y0), (x1, y1))
        if grid[x0:x1, y0:y1].all() and grid.sum() == (x1 - x0) * (y1 - y0)
        else None
    )


def make_sim(spec: MapSpec) -> Sim:
    roster = U.make_roster(spec.allies, spec.enemies)
    path, cliff = terrain(spec.terrain)
    grids = np.stack([path, cliff, np.ones_like(path)])
    friendly = roster.is_ally[:, None] == roster.is_ally[None, :]
    can_heal = roster.healer[:, None] & friendly & roster.biological[None, :]
    return Sim(
        spec=spec,
        roster=roster,
        damage=U.damage_per_hit(roster),
        can_target=U.can_target(roster),
        can_heal=can_heal,
        grids=grids,
        path_grid=path,
        next_hop=None if spec.terrain != "ravine" else next_hop_table(spec.terrain),
        line_units=np.flatnonzero(roster.line_damage),
    )


# ----- terrain tests ---------------------------------------------------------------------
def walkable(grids: Array, layer: Array, pos: Array) -> Array:
    """``[U]`` bool: ``pos [U, 2]`` is inside the map on a cell walkable for ``layer``."""
    cell = jnp.floor(pos).astype(jnp.int32)
    inside = jnp.all((cell >= 0) & (cell < MAP_SIZE), -1)
    cell = jnp.clip(cell, 0, MAP_SIZE - 1)
    return inside & grids[layer, cell[:, 0], cell[:, 1]]


def in_boxes(lo: Array, hi: Array, pos: Array) -> Array:
    """``[U]`` bool: ``lo <= pos < hi`` (per-unit boxes, ``[U, 2]``): rectangular terrain."""
    return jnp.all((pos >= lo) & (pos < hi), -1)
