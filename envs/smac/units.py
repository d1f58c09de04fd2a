"""SC2 unit stats for the SMAC maps (values from shared/SMAC_REFERENCE.md, sections 1 and 5).

Time is in game seconds ("game-s", Normal speed, 16 game loops each); SMAC's agent step is
8 loops = 0.5 game-s. Everything here is static (numpy) and becomes per-unit constant arrays
of a map's :class:`Roster`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Collision layers: units collide only with units of the same layer.
GROUND, COLOSSUS_LAYER, AIR = 0, 1, 2
# Bonus-damage attribute.
NO_BONUS, VS_LIGHT, VS_ARMORED = 0, 1, 2


@dataclass(frozen=True)
class UnitType:
    """Body and weapon of one SC2 unit type (no upgrades)."""

    name: str
    health: float
    shield: float
    armor: float
    light: bool
    armored: bool
    biological: bool
    radius: float
    speed: float  # game-s units per game-s
    damage: float = 0.0  # per hit
    hits: int = 0  # hits per volley (zealot blades, colossus beams)
    bonus: float = 0.0
    bonus_vs: int = NO_BONUS
    range: float = 0.0  # edge-to-edge weapon range
    cooldown: float = 1.0  # game-s between volleys
    hits_air: bool = False
    hits_ground: bool = True
    layer: int = GROUND
    is_air: bool = False  # only air-capable weapons can target it
    line_damage: bool = False  # colossus beams: a 2.8 x 0.3 strip across the target
    healer: bool = False
    hp_regen: float = 0.0  # HP per game-s (zerg)
    cooldown_divisor: float = 15.0  # SMAC's unit_max_cooldown (state feature)
    sc2_race: str = "T"


MARINE = UnitType(
    "marine", 45, 0, 0, True, False, True, 0.375, 2.25,
    damage=6, hits=1, range=5, cooldown=0.8608, hits_air=True, cooldown_divisor=15,
)  # fmt: skip
MARAUDER = UnitType(
    "marauder", 125, 0, 1, False, True, True, 0.5625, 2.25,
    damage=10, hits=1, bonus=10, bonus_vs=VS_ARMORED, range=6, cooldown=1.5,
    cooldown_divisor=25,
)  # fmt: skip
MEDIVAC = UnitType(
    "medivac", 150, 0, 1, False, True, False, 0.75, 2.75,
    hits_ground=False, layer=AIR, is_air=True, healer=True, cooldown_divisor=200,
)  # fmt: skip
STALKER = UnitType(
    "stalker", 80, 80, 1, False, True, False, 0.625, 2.9531,
    damage=13, hits=1, bonus=5, bonus_vs=VS_ARMORED, range=6, cooldown=1.87, hits_air=True,
    cooldown_divisor=35, sc2_race="P",
)  # fmt: skip
ZEALOT = UnitType(
    "zealot", 100, 50, 1, True, False, True, 0.5, 2.25,
    damage=8, hits=2, range=0.1, cooldown=1.2, cooldown_divisor=22, sc2_race="P",
)  # fmt: skip
COLOSSUS = UnitType(
    "colossus", 200, 150, 1, False, True, False, 1.0, 2.25,
    damage=10, hits=2, bonus=5, bonus_vs=VS_LIGHT, range=7, cooldown=1.5,
    layer=COLOSSUS_LAYER, line_damage=True, cooldown_divisor=24, sc2_race="P",
)  # fmt: skip
ZERGLING = UnitType(
    "zergling", 35, 0, 0, True, False, True, 0.375, 2.9531,
    damage=5, hits=1, range=0.1, cooldown=0.696, hp_regen=0.2734, cooldown_divisor=11,
    sc2_race="Z",
)  # fmt: skip

UNIT_TYPES: dict[str, UnitType] = {
    u.name: u for u in (MARINE, MARAUDER, MEDIVAC, STALKER, ZEALOT, COLOSSUS, ZERGLING)
}
# The stock (enemy) medivac is slower than SMAC's Medivac_RL (2.5 vs 2.75 game-s).
STOCK_MEDIVAC_SPEED = 2.5

# Shared SC2 constants (game-s).
SHIELD_REGEN_DELAY = 10.0
SHIELD_REGEN_RATE = 2.0
HEAL_RATE = 9.0  # HP per game-s
HEAL_HP_PER_ENERGY = 3.0
HEAL_START_ENERGY = 5.0
HEAL_RANGE = 4.0
ENERGY_START = 50.0
ENERGY_MAX = 200.0
ENERGY_REGEN = 0.5625
MIN_SCAN_RANGE = 5.0
RANGE_SLOP = 1.0
ARMOR_FLOOR = 0.5  # an armored hit never does less than this to HP
COOLDOWN_JITTER = (-0.0625, 0.125)  # SC2's random weapon delay, game-s
LINE_HALF_WIDTH = 1.4  # colossus strip: 2.8 wide (across the shot) ...
LINE_HALF_DEPTH = 0.15  # ... and 0.3 deep (along it)


@dataclass(frozen=True)
class Roster:
    """Per-unit constants of one map, allies first then enemies: every array is ``[U]``."""

    type_names: tuple[str, ...]
    is_ally: np.ndarray
    health: np.ndarray
    shield: np.ndarray
    armor: np.ndarray
    radius: np.ndarray
    speed: np.ndarray
    damage: np.ndarray
    hits: np.ndarray
    bonus: np.ndarray
    bonus_vs: np.ndarray
    light: np.ndarray
    armored: np.ndarray
    biological: np.ndarray
    range: np.ndarray
    scan_range: np.ndarray
    cooldown: np.ndarray
    hits_air: np.ndarray
    hits_ground: np.ndarray
    is_air: np.ndarray
    layer: np.ndarray
    line_damage: np.ndarray
    healer: np.ndarray
    attacker: np.ndarray
    hp_regen: np.ndarray
    cooldown_divisor: np.ndarray

    @property
    def n_units(self) -> int:
        return len(self.type_names)


def make_roster(ally_types: tuple[str, ...], enemy_types: tuple[str, ...]) -> Roster:
    """Build the per-unit constant arrays for ``allies + enemies``."""
    names = tuple(ally_types) + tuple(enemy_types)
    units = [UNIT_TYPES[n] for n in names]
    is_ally = np.array([True] * len(ally_types) + [False] * len(enemy_types))

    def col(field: str, dtype=np.float32) -> np.ndarray:
        return np.array([getattr(u, field) for u in units], dtype=dtype)

    speed = col("speed")
    speed = np.where((~is_ally) & col("healer", bool), STOCK_MEDIVAC_SPEED, speed)
    rng = col("range")
    return Roster(
        type_names=names,
        is_ally=is_ally,
        health=col("health"),
        shield=col("shield"),
        armor=col("armor"),
        radius=col("radius"),
        speed=speed.astype(np.float32),
        damage=col("damage"),
        hits=col("hits", np.int32),
        bonus=col("bonus"),
        bonus_vs=col("bonus_vs", np.int32),
        light=col("light", bool),
        armored=col("armored", bool),
        biological=col("biological", bool),
        range=rng,
        scan_range=np.maximum(MIN_SCAN_RANGE, rng + 0.5).astype(np.float32),
        cooldown=col("cooldown"),
        hits_air=col("hits_air", bool),
        hits_ground=col("hits_ground", bool),
        is_air=col("is_air", bool),
        layer=col("layer", np.int32),
        line_damage=col("line_damage", bool),
        healer=col("healer", bool),
        attacker=col("hits", np.int32) > 0,
        hp_regen=col("hp_regen"),
        cooldown_divisor=col("cooldown_divisor"),
    )


def damage_per_hit(roster: Roster) -> np.ndarray:
    """``[U, U]`` damage of one hit of attacker ``a`` on target ``t`` (base + bonus)."""
    has_attr = np.where(
        roster.bonus_vs[:, None] == VS_LIGHT,
        roster.light[None, :],
        np.where(roster.bonus_vs[:, None] == VS_ARMORED, roster.armored[None, :], False),
    )
    return (roster.damage[:, None] + roster.bonus[:, None] * has_attr).astype(np.float32)


def can_target(roster: Roster) -> np.ndarray:
    """``[U, U]`` bool: ``a`` may attack ``t`` (hostile, has a weapon that reaches its layer)."""
    hostile = roster.is_ally[:, None] != roster.is_ally[None, :]
    reach = np.where(roster.is_air[None, :], roster.hits_air[:, None], roster.hits_ground[:, None])
    return hostile & reach & roster.attacker[:, None]
