"""One SC2-like game tick (1/16 game-s), vectorised over every unit (allies, then enemies).

A tick, in order (all decisions use the positions and health at the start of the tick, so
movement and attacks are simultaneous):

1. the scripted enemy AI picks targets (:mod:`envs.smac.ai`);
2. weapon cooldowns count down one tick; units with a valid target in weapon range whose
   cooldown has run out fire (a cooldown of c game-s fires every ceil(16 c) ticks): every
   hit of the volley lands at once (no damage point, projectile flight or the zealot's
   second-blade delay); colossi also hit every hostile ground unit on a 2.8 x 0.3 strip across the
   target; a new cooldown (plus SC2's random delay) starts; medivacs heal;
3. damage: per hit, base + bonus vs attribute; shields absorb first (shield armor 0), the
   rest goes to HP minus armor, never below 0.5 per hit (hits applied in attacker order);
4. everyone else with a goal moves at its speed (straight, or along a precomputed grid path
   on non-convex maps), sliding along unwalkable cells; overlapping units of one collision
   layer are pushed apart (ground units, colossi and flyers are separate layers) by
   the overlaps at the start of the tick;
5. regeneration (shields after 10 game-s without damage, zerg HP, medivac energy); deaths.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from envs.smac import units as U
from envs.smac.ai import enemy_orders
from envs.smac.maps import MAP_SIZE
from envs.smac.world import (
    DT,
    ORDER_ATTACK_MOVE,
    ORDER_MOVE,
    TICKS_PER_STEP,
    Sim,
    World,
)

Array = jax.Array


# ----- geometry --------------------------------------------------------------------------
def pairwise(pos: Array, radius: Array) -> tuple[Array, Array, Array, Array]:
    """``(dx, dy, dist, edge)``, each ``[U, U]``: ``pos[t] - pos[a]`` for rows ``a``.

    x and y are kept apart: ``[U, U, 2]`` arrays vectorise badly on CPU (16x slower here).
    """
    x, y = pos[:, 0], pos[:, 1]
    dx, dy = x[None, :] - x[:, None], y[None, :] - y[:, None]
    dist = jnp.sqrt(dx * dx + dy * dy + 1e-12)
    return dx, dy, dist, dist - radius[:, None] - radius[None, :]


def constrain(ok: Callable[[Array], Array], old: Array, new: Array) -> Array:
    """Move ``old -> new`` but slide along (or stop at) unwalkable cells: ``[U, 2]``."""
    x_only = jnp.stack([new[:, 0], old[:, 1]], -1)
    y_only = jnp.stack([old[:, 0], new[:, 1]], -1)
    ok, okx, oky = (ok(p) for p in (new, x_only, y_only))
    out = jnp.where(okx[:, None], x_only, jnp.where(oky[:, None], y_only, old))
    return jnp.where(ok[:, None], new, out)


def waypoints(next_hop: Array, pos: Array, goal: Array, use_path: Array) -> Array:
    """``[U, 2]``: the centre of the next cell on the grid path to ``goal`` (or ``goal``)."""

    def cell_index(p: Array) -> Array:
        c = jnp.clip(jnp.floor(p).astype(jnp.int32), 0, MAP_SIZE - 1)
        return c[:, 0] * MAP_SIZE + c[:, 1]

    hop = next_hop[cell_index(pos), cell_index(goal)].astype(jnp.int32)
    centre = jnp.stack([hop // MAP_SIZE, hop % MAP_SIZE], -1).astype(pos.dtype) + 0.5
    return jnp.where((use_path & (hop >= 0))[:, None], centre, goal)


def separation(
    dx: Array, dy: Array, dist: Array, radius: Array, layer: Array, alive: Array
) -> Array:
    """``[U, 2]`` push that separates overlapping live units of one layer (half the overlap
    each), from the pairwise geometry ``dx, dy, dist [U, U]`` of the start of the tick."""
    n = dist.shape[0]
    pair = (layer[:, None] == layer[None, :]) & alive[:, None] & alive[None, :]
    pair = pair & ~jnp.eye(n, dtype=bool)
    overlap = jnp.where(pair, jax.nn.relu(radius[:, None] + radius[None, :] - dist), 0.0)
    scale = 0.5 * overlap / dist
    return -jnp.stack([jnp.sum(dx * scale, 1), jnp.sum(dy * scale, 1)], -1)


# ----- combat ----------------------------------------------------------------------------
def line_hits(sim: Sim, pos: Array, alive: Array, target: Array, fire: Array) -> Array:
    """``[L, U]`` bool: units on each firing colossus's beam strip (hostile, ground, alive)."""
    rows = sim.line_units
    r = jnp.asarray(sim.roster.radius)
    shooter, tgt = pos[rows], pos[jnp.clip(target[rows], 0)]
    u = tgt - shooter
    u = u / (jnp.linalg.norm(u, axis=-1, keepdims=True) + 1e-6)
    v = jnp.stack([-u[:, 1], u[:, 0]], -1)
    rx = pos[None, :, 0] - tgt[:, None, 0]
    ry = pos[None, :, 1] - tgt[:, None, 1]
    along = jnp.abs(rx * u[:, None, 0] + ry * u[:, None, 1])
    across = jnp.abs(rx * v[:, None, 0] + ry * v[:, None, 1])
    on_strip = (across <= U.LINE_HALF_WIDTH + r[None, :]) & (
        along <= U.LINE_HALF_DEPTH + r[None, :]
    )
    ok = jnp.asarray(sim.can_target[rows] & ~sim.roster.is_air[None, :]) & alive[None, :]
    return on_strip & ok & fire[rows][:, None]


def apply_damage(
    health: Array, shield: Array, armor: Array, hits: Array, dmg: Array
) -> tuple[Array, Array, Array]:
    """Apply simultaneous volleys. ``hits [A, T]`` (0, 1 or 2 hits of ``dmg [A, T]`` each).

    Per hit, shields absorb first; the rest hits HP minus the target's armor, at least
    ``min(rest, 0.5)``. Hits on one target are taken in attacker order (a cumulative sum
    over attackers gives each volley the shield left by the earlier ones).
    Returns ``(health [T], shield [T], damaged [T] bool)``.
    """
    raw = hits * dmg
    # before[a, t]: damage of the volleys of attackers a' < a on t (a lower-triangular sum)
    n = raw.shape[0]
    tri = jnp.asarray(np.tri(n, k=-1, dtype=np.float32))
    # (cumsum is slow on CPU; a tiny dot is slow unbatched: broadcast-sum for small maps)
    before = jnp.sum(tri[:, :, None] * raw[None], 1) if n <= 24 else tri @ raw
    s0 = jax.nn.relu(shield[None, :] - before)

    def one_hit(s: Array, active: Array) -> tuple[Array, Array]:
        absorbed = jnp.where(active, jnp.minimum(s, dmg), 0.0)
        rest = jnp.where(active, dmg - absorbed, 0.0)
        to_hp = jnp.where(
            rest > 0, jnp.maximum(rest - armor[None, :], jnp.minimum(rest, U.ARMOR_FLOOR)), 0.0
        )
        return s - absorbed, to_hp

    s1, hp1 = one_hit(s0, hits >= 1)
    _, hp2 = one_hit(s1, hits >= 2)
    shield_loss = jnp.minimum(shield, jnp.sum(raw, 0))
    hp_loss = jnp.sum(hp1 + hp2, 0)
    damaged = jnp.any(hits > 0, axis=0)
    return jax.nn.relu(health - hp_loss), shield - shield_loss, damaged


# ----- the tick --------------------------------------------------------------------------
def tick(sim: Sim, w: World, jitter: Array) -> World:
    """Advance the world by one game tick. ``jitter [U]``: this step's cooldown delays."""

    ro = sim.roster
    radius = jnp.asarray(ro.radius)
    layer = jnp.asarray(ro.layer)
    healer = jnp.asarray(ro.healer)
    n = sim.n_units
    alive = w.alive
    dx, dy, dist, edge = pairwise(w.pos, radius)

    target, dest = enemy_orders(sim, w, edge)
    t_idx = jnp.clip(target, 0)
    pick = jax.nn.one_hot(t_idx, n, dtype=jnp.float32)  # [U, U]: row a selects its target

    def of_target(x: Array) -> Array:  # x[target[a]] for every a, as a masked reduction
        return jnp.sum(pick * x[None, :], 1)

    has_t = (target >= 0) & alive & (of_target(alive.astype(jnp.float32)) > 0)
    valid_attack = has_t & (jnp.sum(pick * jnp.asarray(sim.can_target), 1) > 0)
    reach = jnp.where(healer, U.HEAL_RANGE, jnp.asarray(ro.range))
    t_edge = jnp.sum(pick * edge, 1)
    in_reach = t_edge <= reach

    # Fire and heal (from the positions at the start of the tick). The cooldown is counted
    # down before the ready check, as SC2 runs a weapon's cooldown once per game loop and
    # fires on the first loop where it has run out: a cooldown of c game-s fires every
    # ceil(16 c) loops (a marine's 0.8608 game-s = 13.8 loops: every 14, SMAC_REFERENCE
    # §1b). Checking first and counting after made every weapon one loop slower.
    counted_down = jnp.maximum(w.cooldown - DT, 0.0)
    fire = valid_attack & in_reach & (counted_down <= 0)
    hits = pick * (fire * jnp.asarray(ro.hits))[:, None]
    if len(sim.line_units):
        strip = line_hits(sim, w.pos, alive, target, fire)
        beam = strip * jnp.asarray(ro.hits)[sim.line_units][:, None]
        hits = hits.at[sim.line_units].set(jnp.maximum(hits[sim.line_units], beam))
    armor = jnp.asarray(ro.armor)
    if np.any(ro.shield > 0):
        health, shield, damaged = apply_damage(
            w.health, w.shield, armor, hits, jnp.asarray(sim.damage)
        )
    else:  # no shields on the map: every hit goes to HP
        per_hit = np.maximum(sim.damage - ro.armor[None, :], U.ARMOR_FLOOR)
        health = jax.nn.relu(w.health - jnp.sum(hits * jnp.asarray(per_hit), 0))
        shield, damaged = w.shield, jnp.any(hits > 0, axis=0)
    max_hp = jnp.asarray(ro.health)
    dead = health <= 0  # killed this tick: no heal or regeneration brings it back
    energy, heal_ok, valid_heal = w.energy, w.healing, jnp.zeros(n, bool)
    if np.any(ro.healer):
        valid_heal = has_t & (jnp.sum(pick * jnp.asarray(sim.can_heal), 1) > 0)
        t_health = of_target(w.health)
        heal_ok = valid_heal & in_reach & (t_health < of_target(max_hp)) & (w.energy > 0)
        heal_ok = heal_ok & (w.healing | (w.energy >= U.HEAL_START_ENERGY))
        amount = jnp.minimum(U.HEAL_RATE * DT, w.energy * U.HEAL_HP_PER_ENERGY)
        heal = jnp.where(heal_ok, jnp.minimum(amount, of_target(max_hp) - t_health), 0.0)
        energy = w.energy - heal / U.HEAL_HP_PER_ENERGY
        health = health + jnp.sum(pick * heal[:, None], 0)
        energy = jnp.where(healer, jnp.minimum(energy + U.ENERGY_REGEN * DT, U.ENERGY_MAX), energy)
    valid = valid_attack | valid_heal
    cooldown = jnp.where(fire, jnp.asarray(ro.cooldown) + jitter, counted_down)

    # Movement: chase a target out of reach, or go to the destination.
    chase = valid & ~in_reach
    goes = (w.order == ORDER_MOVE) | (w.order == ORDER_ATTACK_MOVE)
    moving = alive & (chase | (goes & ~valid))
    t_pos = jnp.stack([of_target(w.pos[:, 0]), of_target(w.pos[:, 1])], -1)
    goal = jnp.where(chase[:, None], t_pos, dest)
    remaining = jnp.where(chase, t_edge - reach + 0.05, jnp.linalg.norm(dest - w.pos, axis=-1))
    if sim.next_hop is not None:
        use_path = jnp.asarray(ro.layer == U.GROUND)
        goal = waypoints(jnp.asarray(sim.next_hop), w.pos, goal, use_path)
    heading = goal - w.pos
    heading = heading / (jnp.linalg.norm(heading, axis=-1, keepdims=True) + 1e-6)
    step = jnp.clip(remaining, 0.0, jnp.asarray(ro.speed) * DT)
    new_pos = w.pos + heading * jnp.where(moving, step, 0.0)[:, None]
    ok = sim.walk_fn()
    pos = constrain(ok, w.pos, new_pos)
    # Collisions: pushed apart by the overlaps at the start of the tick (one tick of lag).
    pushed = pos + jnp.where(alive[:, None], separation(dx, dy, dist, radius, layer, alive), 0.0)
    pos = jnp.where(ok(pushed)[:, None], pushed, pos)

    # Regeneration and deaths.
    since = jnp.where(damaged, 0.0, w.since_damage + DT)
    if np.any(ro.shield > 0):
        regen = since >= U.SHIELD_REGEN_DELAY
        max_sh = jnp.asarray(ro.shield)
        shield = jnp.where(regen, jnp.minimum(shield + U.SHIELD_REGEN_RATE * DT, max_sh), shield)
    if np.any(ro.hp_regen > 0):
        health = jnp.minimum(health + jnp.asarray(ro.hp_regen) * DT, max_hp)
    return World(
        pos=pos,
        health=jnp.where(dead, 0.0, health),
        shield=jnp.where(dead, 0.0, shield),
        energy=energy,
        cooldown=cooldown,
        since_damage=since,
        order=w.order,
        target=jnp.where(dead, -1, target),
        dest=dest,
        healing=heal_ok,
    )


def run_step(sim: Sim, w: World, key: Array) -> World:
    """Advance the world by one agent step (``TICKS_PER_STEP`` ticks)."""
    lo, hi = U.COOLDOWN_JITTER
    jitter = jax.random.uniform(key, (sim.n_units,), minval=lo, maxval=hi)
    return jax.lax.fori_loop(0, TICKS_PER_STEP, lambda _, x: tick(sim, x, jitter), w)
