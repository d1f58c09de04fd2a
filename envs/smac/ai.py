"""The scripted enemy AI, a stand-in for SC2's built-in Computer player (SMAC_REFERENCE §4).

At spawn every enemy gets SMAC's map-trigger order: attack-move to the allied spawn point
(2c_vs_64zg: attack the allies, i.e. always target the nearest colossus). Each tick, an
enemy with a weapon follows SC2's automatic targeting, simplified:

* candidates are live allies it can hit within its scan range (max(5, weapon range + 0.5),
  edge to edge) plus any ally currently attacking it (at any distance);
* units with a weapon ("threats") before those without (a medivac), then the closest;
* the current target is kept while it stays valid and within scan range + 1 (range slop),
  unless a threat appears while it is attacking a non-threat;
* with no candidate it carries on to its attack-move point.

An enemy medivac heals the nearest damaged biological friend, and otherwise follows the
centroid of its live army. Not modelled: the Computer player's own micro at difficulty 7,
smart-casting, and SC2's exact acquisition timings.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from envs.smac import units as U
from envs.smac.simulation import Sim, World

Array = jax.Array
_FAR = 1e6


def enemy_orders(sim: Sim, w: World, edge: Array) -> tuple[Array, Array]:
    """``(target [U], dest [U, 2])``: enemy rows replaced by the AI's choice, allies as is.

    ``edge [U, U]``: edge-to-edge distances at the start of the tick.
    """
    ro = sim.roster
    alive = w.alive
    n = sim.n_units
    rows = jnp.arange(n)
    enemy = jnp.asarray(~ro.is_ally)
    valid = jnp.asarray(sim.can_target) & alive[None, :]
    threat = jnp.asarray(ro.attacker)
    scan = jnp.asarray(ro.scan_range)[:, None]
    attacking_me = (w.target[None, :] == rows[:, None]) & jnp.asarray(ro.is_ally & ro.attacker)[
        None, :
    ]
    cand = valid & ((edge <= scan) | attacking_me)
    score = edge + _FAR * (~threat)[None, :]
    best = jnp.argmin(jnp.where(cand, score, jnp.inf), axis=1)
    any_cand = jnp.any(cand, axis=1)
    threat_cand = jnp.any(cand & threat[None, :], axis=1)
    if sim.spec.attack_point is None:  # attack the allies: nearest one, any distance
        fallback = jnp.where(
            jnp.any(valid, 1), jnp.argmin(jnp.where(valid, score, jnp.inf), axis=1), -1
        )
    else:
        fallback = jnp.full((n,), -1)
    cur = jax.nn.one_hot(w.target, n, dtype=bool)  # all False for -1
    near = (edge <= scan + U.RANGE_SLOP) | attacking_me
    keep = jnp.any(cur & valid & near & (threat[None, :] | ~threat_cand[:, None]), axis=1)
    fighter = jnp.where(keep, w.target, jnp.where(any_cand, best, fallback))

    # Enemy healers: nearest damaged biological friend; else follow the army's centroid.
    target, dest = jnp.where(enemy, fighter, w.target), w.dest
    if np.any(ro.healer & ~ro.is_ally):
        max_hp = jnp.asarray(ro.health)
        hurt = jnp.asarray(sim.can_heal) & (alive & (w.health < max_hp))[None, :]
        heal_t = jnp.where(jnp.any(hurt, 1), jnp.argmin(jnp.where(hurt, edge, jnp.inf), axis=1), -1)
        army = jnp.asarray(~ro.is_ally & ~ro.healer) & alive
        centroid = jnp.sum(w.pos * army[:, None], 0) / jnp.maximum(jnp.sum(army), 1)
        centroid = jnp.where(jnp.any(army), centroid, w.pos.mean(0))
        enemy_healer = jnp.asarray(ro.healer & ~ro.is_ally)
        target = jnp.where(enemy_healer, heal_t, target)
        dest = jnp.where(enemy_healer[:, None], centroid[None, :], dest)
    return target, dest
