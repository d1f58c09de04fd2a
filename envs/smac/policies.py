"""Scripted team policies for SMAC maps (baselines and tests)."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from envs.smac.env import DIRECTIONS, N_NO_ATTACK, SMAC, SMACState, distances

Array = jax.Array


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
    healer = jnp.asarray(env.sim.roster.healer[:n])
    fighters = alive[:n] & ~healer
    team = jnp.where(jnp.any(fighters), fighters, alive[:n])
    centroid = jnp.sum(pos * team[:, None], 0) / jnp.maximum(jnp.sum(team), 1)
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
    # Medivacs: heal the lowest-health reachable ally, else follow the centroid.
    hp = w.health[:n] / jnp.asarray(env.sim.roster.health[:n])
    heal_ok = can_attack[:, :n] & (hp < 1.0)[None, :]
    patient = jnp.argmin(jnp.where(heal_ok, hp[None, :], jnp.inf), axis=1)
    follow = _move_towards(avail, pos, jnp.broadcast_to(centroid, pos.shape))
    follow = jnp.where(jnp.linalg.norm(centroid - pos, axis=-1) > 2.0, follow, 1)
    care = jnp.where(jnp.any(heal_ok, 1), N_NO_ATTACK + patient, follow)
    actions = jnp.where(healer, care, fight)
    return jnp.where(alive[:n], actions, 0).astype(jnp.int32)


def evaluate(
    env: SMAC, policy: Callable[[SMAC, SMACState], Array], key: Array, n_episodes: int
) -> dict[str, Array]:
    """Run ``n_episodes`` vmapped episodes of a deterministic team ``policy(env, state)``.

    Returns per-episode ``return``, ``won`` and ``length`` (``[n_episodes]`` each). Jittable
    (``env`` and ``policy`` static).
    """

    def episode(key: Array) -> dict[str, Array]:
        _, state = env.reset(key)

        def body(carry, k):
            state, done, ret, won, length = carry
            _, nxt, r, d, info = env.step(k, state, policy(env, state))
            state = jax.tree.map(lambda a, b: jnp.where(done, a, b), state, nxt)
            carry = (
                state,
                done | d,
                ret + jnp.where(done, 0.0, r),
                won | (~done & info["won"]),
                length + (~done).astype(jnp.int32),
            )
            return carry, None

        init = (state, jnp.bool_(False), jnp.float32(0), jnp.bool_(False), jnp.int32(0))
        carry, _ = jax.lax.scan(body, init, jax.random.split(key, env.max_steps))
        return {"return": carry[2], "won": carry[3], "length": carry[4]}

    return jax.vmap(episode)(jax.random.split(key, n_episodes))
