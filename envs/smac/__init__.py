"""SMAC-style StarCraft II micromanagement maps re-simulated in pure JAX.

Registered as ``smac:<map>`` for 1c3s5z, 3s_vs_5z, MMM2, 8m, 2c_vs_64zg and 25m; SMAC's
interface (see :mod:`envs.smac.env`), sizes, reward and episode limits; jittable and
vmappable. Units carry SC2's stats (:mod:`envs.smac.units`); the battle is simulated at SC2's
tick rate, 8 ticks per agent step (:mod:`envs.smac.simulation`); enemies follow a scripted
AI (:mod:`envs.smac.ai`); formations and terrain come from the map files
(:mod:`envs.smac.maps`).

Simplifications of SC2 (all deliberate; SMAC_REFERENCE.md has the facts):

* Time: SC2's game clock (16 ticks per game-s, Normal-speed stats), 8 ticks per agent step.
  Allies act only on their orders, as SMAC's passive ``_RL`` units: a unit whose attack
  target dies mid-step stands idle until the next step; orders are re-issued every step.
* Terrain: the maps' pathing grids at one-unit cells (3s_vs_5z: the whole 32 x 32; its odd
  flag column at x = 31 is ignored); units slide along unwalkable cells.
  No heights or vision rules (the maps switch fog off), colossi walk over cliffs (any cell
  with a height level) and over ground units, medivacs fly anywhere in the 32 x 32 map.
* Pathing: straight lines on the convex maps; on 2c_vs_64zg ground units follow a
  precomputed 8-connected shortest grid path (cell centre to cell centre), not SC2's
  navmesh. Collisions: overlapping units of one layer (ground, colossi, flyers) are pushed
  apart by half their overlap each tick, measured at the start of the tick (no RVO or
  steering, no SC2 unit pushing).
* Combat: all hits of a volley land on the tick the weapon fires (no damage point, projectile
  flight, zealot second-blade delay or beam sweep); a weapon's cooldown counts down once per
  tick and it fires on the tick the cooldown runs out (every ceil(16 c) ticks for a
  cooldown of c game-s, as SC2 counts it per loop), and each new cooldown gets SC2's
  random delay;
  attacks are edge-to-edge ranges; a unit chases its target until in range; an attack
  order on a unit its weapon cannot hit (marauder on a medivac) leaves it standing, as
  SC2 rejects that order. Damage: base +
  bonus per hit, shields first, armor per hit on HP with a 0.5 floor; hits on one target in
  one tick are applied in unit order. Colossus beams: instant 2.8 x 0.3 strip on the target.
* Medivac heal: 9 HP/game-s at 1 energy per 3 HP, range 4 (edge to edge), biological
  targets, 5 energy to start after a pause, energy regen 0.5625/game-s.
* Enemy AI: a scripted stand-in for SC2's Computer player (see :mod:`envs.smac.ai`).
* Formations: smaclite's packed grid around SMAC's spawn points (SC2 spreads units by its
  own placement search); optional ``spawn_noise``.
* SMAC quirks kept: the reward's ``abs`` (regeneration and healing count as reward), the
  medivac's "attackable" enemy feature copying its heal availability for ally j, MMM win /
  loss rules. Changed on purpose: a time-out is a truncation (SMAC calls it terminated).
"""

from __future__ import annotations

from envs import register
from envs.smac.env import SMAC, SMACState
from envs.smac.maps import MAPS
from envs.smac.policies import evaluate, focus_fire_policy, kite_policy

__all__ = ["MAPS", "SMAC", "SMACState", "evaluate", "focus_fire_policy", "kite_policy"]


def _factory(map_name: str):
    def make(spawn_noise: float = 0.0) -> SMAC:
        return SMAC(map_name, spawn_noise=spawn_noise)

    make.__doc__ = f"SMAC map {map_name} (see envs.smac)."
    return make


for _name in MAPS:
    register(f"smac:{_name}", _factory(_name))
