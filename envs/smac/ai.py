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
from envs.smac.world import Sim, World

Array = jax.Array
_FAR = 1e6


def enemy_orders(sim: Sim, w: World, edge: Array) -> tuple[Array, Array]:
    """``(target [U], dest [U, 2])``: enemy rows replaced by the AI's choice, allies as is.

    ``edge [U, U]``: edge-to-edge distances at the start of the tick. Only the enemy-by-ally
    block ``[E, N]`` (and enemy-by-enemy for a healer) is looked at.
    """
    ro = sim.roster
    a = sim.spec.n_agents
    alive = w.alive
    e_edge = edge[a:, :a]  # [E, N]
    valid = jnp.asarray(sim.can_target[a:, :a]) & alive[None, :a]
    threat = jnp.asarray(ro.attacker[:a])
    scan = jnp.asarray(ro.scan_range[a:])[:, None]
    enemy_ids = jnp.arange(a, sim.n_units)
    attacking_me = (w.target[None, :a] == enemy_ids[:, None]) & threat[None, :]
    cand = valid & ((e_edge <= scan) | attacking_me)
    score = e_edge + _FAR * (~threat)[None, :]
    best = jnp.argmin(jnp.where(cand, score, jnp.inf), axis=1)
    any_cand = jnp.any(cand, axis=1)
    threat_cand = jnp.any(cand & threat[None, :], axis=1)
    if sim.spec.attack_point is None:  # attack the allies: nearest one, any distance
        fallback = jnp.where(
            jnp.any(valid, 1), jnp.argmin(jnp.where(valid, score, jnp.inf), axis=1), -1
        )
    else:
        fallback = jnp.full((sim.n_units - a,), -1)
    current = w.target[a:]
    cur = jax.nn.one_hot(current, a, dtype=bool)  # all False for -1
    near = (e_edge <= scan + U.RANGE_SLOP) | attacking_me
    keep = jnp.any(cur & valid & near & (threat[None, :] | ~threat_cand[:, None]), axis=1)
    fighter = jnp.where(keep, current, jnp.where(any_cand, best, fallback))

    # Enemy healers: nearest damaged biological friend; else follow the army's centroid.
    dest = w.dest
    healer = ro.healer[a:]
    if np.any(healer):
        max_hp = jnp.asarray(ro.health[a:])
        hurt = jnp.asarray(sim.can_heal[a:, a:]) & (alive[a:] & (w.health[a:] < max_hp))[None]
        nearest = jnp.argmin(jnp.where(hurt, edge[a:, a:], jnp.inf), axis=1)
        heal_t = jnp.where(jnp.any(hurt, 1), a + nearest, -1)
        army = jnp.asarray(~healer) & alive[a:]
        pos = w.pos[a:]
        centroid = jnp.sum(pos * army[:, None], 0) / jnp.maximum(jnp.sum(army), 1)
        centroid = jnp.where(jnp.any(army), centroid, pos.mean(0))
        fighter = jnp.where(jnp.asarray(healer), heal_t, fighter)
        e_dest = jnp.where(jnp.asarray(healer)[:, None], centroid[None, :], dest[a:])
        dest = dest.at[a:].set(e_dest)
    target = w.target.at[a:].set(fighter.astype(w.target.dtype))
    return target, dest
