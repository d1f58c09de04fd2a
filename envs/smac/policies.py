"""Scripted team policies for SMAC maps (baselines and tests)."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from envs.smac.env import DIRECTIONS, MOVE_AMOUNT, N_NO_ATTACK, SMAC, SMACState, distances
from envs.smac.maps import MAP_SIZE
from envs.smac.world import as_box

Array = jax.Array

# kite_policy's settings, chosen on smac:3s_vs_5z (32 episodes each; wall 0: no wins):
# a unit whose weapon cannot fire this step moves away once an enemy is nearer than
# KITE_DANGER (centre distance; a stalker's weapon reaches 7.1 from a zealot's centre);
# a weapon fires within the step when its cooldown is under KITE_READY game-s (a step is 8
# ticks of 1/16 game-s); a move landing within 4 of the pathable area's edge costs KITE_WALL
# per unit nearer, so that fleeing units are not cornered.
KITE_DANGER, KITE_READY, KITE_WALL = 5.5, 0.5, 1.0


def _move_towards(avail: Array, pos: Array, goal: Array) -> Array:
    """``[N]``: the available move (2-5) pointing most toward ``goal [N, 2]``; else stop."""
    score = (goal - pos) @ jnp.asarray(DIRECTIONS).T  # [N, 4]
    score = jnp.where(avail[:, 2:N_NO_ATTACK], score, -jnp.inf)
    return jnp.where(jnp.any(avail[:, 2:N_NO_ATTACK], 1), 2 + jnp.argmax(score, 1), 1)


def focus_fire_policy(env: SMAC, state: SMACState) -> Array:
    """``[N]`` actions: the whole team focuses the live enemy nearest to its centroid.

    Each fighter attacks that enemy when it is in shoot range, else the nearest enemy it can
    attack, else moves toward the focus target. A medivac heals the most damaged ally it can
    reach, else follows the team's centroid. Dead agents no-op. Deterministic.
    """
    n = env.num_agents
    w = state.world
    avail = env.avail_actions(state)
    alive = w.alive
    pos = w.pos[:n]
    centroid = _team_centroid(env, state)
    d_centre = jnp.linalg.norm(w.pos[n:] - centroid, axis=-1)
    focus = jnp.argmin(jnp.where(alive[n:], d_centre, jnp.inf))
    can_attack = avail[:, N_NO_ATTACK:]
    d_enemy = distances(pos, w.pos[n:])
    nearest = jnp.argmin(jnp.where(can_attack, d_enemy, jnp.inf), axis=1)
    chase = _move_towards(avail, pos, jnp.broadcast_to(w.pos[n + focus], pos.shape))
    fight = jnp.where(
        can_attack[:, focus],
        N_NO_ATTACK + focus,
        jnp.where(jnp.any(can_attack, 1), N_NO_ATTACK + nearest, chase),
    )
    return _team_actions(env, state, avail, fight, centroid)


def _team_centroid(env: SMAC, state: SMACState) -> Array:
    """``[2]``: the centroid of the live fighters (of the live agents if only medivacs live)."""
    n = env.num_agents
    alive = state.world.alive[:n]
    fighters = alive & ~jnp.asarray(env.sim.roster.healer[:n])
    team = jnp.where(jnp.any(fighters), fighters, alive)
    return jnp.sum(state.world.pos[:n] * team[:, None], 0) / jnp.maximum(jnp.sum(team), 1)


def _team_actions(
    env: SMAC, state: SMACState, avail: Array, fight: Array, centroid: Array
) -> Array:
    """``[N]``: ``fight`` for the fighters; a medivac heals the lowest-health ally it can
    reach, else follows ``centroid [2]`` (the fighters'); dead agents no-op."""
    n = env.num_agents
    w = state.world
    pos = w.pos[:n]
    hp = w.health[:n] / jnp.asarray(env.sim.roster.health[:n])
    heal_ok = avail[:, N_NO_ATTACK:][:, :n] & (hp < 1.0)[None, :]
    patient = jnp.argmin(jnp.where(heal_ok, hp[None, :], jnp.inf), axis=1)
    follow = _move_towards(avail, pos, jnp.broadcast_to(centroid, pos.shape))
    follow = jnp.where(jnp.linalg.norm(centroid - pos, axis=-1) > 2.0, follow, 1)
    care = jnp.where(jnp.any(heal_ok, 1), N_NO_ATTACK + patient, follow)
    actions = jnp.where(jnp.asarray(env.sim.roster.healer[:n]), care, fight)
    return jnp.where(w.alive[:n], actions, 0).astype(jnp.int32)


def kite_policy(env: SMAC, state: SMACState) -> Array:
    """``[N]`` actions: ranged fighters shoot when their weapon is ready and step back
    while it is not (what wins smac:3s_vs_5z, stalkers against faster-firing melee zealots).

    A fighter whose weapon fires this step (cooldown under :data:`KITE_READY`) attacks the
    enemy with the least health and shield among those it can attack. Otherwise, with an
    enemy nearer than :data:`KITE_DANGER`, it makes the available move that lands farthest
    from the nearest enemy, less :data:`KITE_WALL` per unit within 4 of the pathable area's
    edge (on a rectangular one); with its weapon ready and no enemy in range it moves toward
    the nearest; else it stops. Medivacs as in :func:`focus_fire_policy`. Deterministic.
    """
    n = env.num_agents
    w = state.world
    avail = env.avail_actions(state)
    pos, enemy = w.pos[:n], w.pos[n:]
    enemy_alive = w.alive[n:]
    can_attack = avail[:, N_NO_ATTACK:]
    ready = w.cooldown[:n] < KITE_READY
    weakest = jnp.argmin(jnp.where(can_attack, (w.health + w.shield)[None, n:], jnp.inf), 1)
    # every move's landing point [N, 4, 2] and its distance to the nearest live enemy
    land = pos[:, None, :] + MOVE_AMOUNT * jnp.asarray(DIRECTIONS)[None]
    gap = jnp.linalg.norm(land[:, :, None, :] - enemy[None, None], axis=-1)
    gap = jnp.min(jnp.where(enemy_alive[None, None], gap, jnp.inf), -1)
    box = as_box(env.sim.path_grid)
    (x0, y0), (x1, y1) = box if box is not None else ((0, 0), (MAP_SIZE, MAP_SIZE))
    edge = jnp.minimum(land - jnp.array([x0, y0]), jnp.array([x1, y1]) - land).min(-1)
    moves = avail[:, 2:N_NO_ATTACK]
    away = jnp.where(moves, gap - KITE_WALL * jnp.maximum(0.0, 4.0 - edge), -jnp.inf)
    toward = jnp.where(moves, -gap, -jnp.inf)
    can_move = jnp.any(moves, 1)
    step_back = jnp.where(can_move, 2 + jnp.argmax(away, 1), 1)
    close_in = jnp.where(can_move, 2 + jnp.argmax(toward, 1), 1)
    nearest = jnp.min(jnp.where(enemy_alive[None], distances(pos, enemy), jnp.inf), 1)
    fight = jnp.where(
        ready & jnp.any(can_attack, 1),
        N_NO_ATTACK + weakest,
        jnp.where(nearest < KITE_DANGER, step_back, jnp.where(ready, close_in, 1)),
    )
    return _team_actions(env, state, avail, fight, _team_centroid(env, state))


def play(
    env: SMAC, policy: Callable[[SMAC, SMACState, Array], Array], key: Array, n_episodes: int
) -> dict[str, Array]:
    """Run ``n_episodes`` vmapped episodes of a team ``policy(env, state, key)`` (its own key
    each step), from ``env.reset``, for the episode limit.

    Returns each step's ``reward``, ``live`` (live agents before the step) and ``real`` (the
    episode not yet over), ``[n_episodes, max_steps]``, and each episode's ``won``
    ``[n_episodes]``; after the episode ends the steps count nothing. Jittable (``env`` and
    ``policy`` static).
    """
    n = env.num_agents

    def episode(key: Array) -> dict[str, Array]:
        _, state = env.reset(key)

        def body(carry, k):
            state, done, won = carry
            _, nxt, r, d, info = env.step(k, state, policy(env, state, jax.random.fold_in(k, 1)))
            out = {
                "reward": jnp.where(done, 0.0, r),
                "live": jnp.where(done, 0, jnp.sum(state.world.alive[:n])),
                "real": ~done,
            }
            state = jax.tree.map(lambda a, b: jnp.where(done, a, b), state, nxt)
            return (state, done | d, won | (~done & info["won"])), out

        init = (state, jnp.bool_(False), jnp.bool_(False))
        (_, _, won), steps = jax.lax.scan(body, init, jax.random.split(key, env.max_steps))
        return {**steps, "won": won}

    return jax.vmap(episode)(jax.random.split(key, n_episodes))


def evaluate(
    env: SMAC, policy: Callable[[SMAC, SMACState], Array], key: Array, n_episodes: int
) -> dict[str, Array]:
    """Run ``n_episodes`` vmapped episodes of a deterministic team ``policy(env, state)``.

    Returns per-episode ``return``, ``won`` and ``length`` (``[n_episodes]`` each). Jittable
    (``env`` and ``policy`` static).
    """
    steps = play(env, lambda env, state, key: policy(env, state), key, n_episodes)
    return {
        "return": jnp.sum(steps["reward"], -1),
        "won": steps["won"],
        "length": jnp.sum(steps["real"], -1, dtype=jnp.int32),
    }
