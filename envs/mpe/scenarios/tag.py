"""``simple_tag`` (Predator-Prey), as in MPE2's ``simple_tag_v3``.

``num_adversaries`` predators (radius 0.075, accel 3, max speed 1.0) come first, then
``num_good`` prey (radius 0.05, accel 4, max speed 1.3); ``num_obstacles`` landmarks (radius
0.2) block everyone. Agents start uniform in ``[-1, 1]^2``, obstacles in ``[-0.9, 0.9]^2``.
Agent ``i`` observes ``[vel_i, pos_i, obstacle_k - pos_i, pos_j - pos_i (j != i),
vel_g (prey g != i)]``, so predators see one more velocity than prey do.
Rewards: every predator gets ``+10`` per touching (predator, prey) pair; a prey gets ``-10``
per predator touching it and ``-bound(|x|) - bound(|y|)`` for leaving the arena, with
``bound(x) = 0 (x < 0.9), 10 (x - 0.9) (x < 1), min(exp(2x - 2), 10)`` otherwise.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from envs.core import others_index
from envs.mpe.env import MPEEnv, MPEState, check_int, distances, flat, rel
from envs.mpe.physics import make_world_spec


def arena_penalty(x: jax.Array) -> jax.Array:
    """MPE2's ``bound`` on ``|coordinate|``, elementwise."""
    return jnp.where(
        x < 0.9, 0.0, jnp.where(x < 1.0, (x - 0.9) * 10, jnp.minimum(jnp.exp(2 * x - 2), 10.0))
    )


class SimpleTag(MPEEnv):
    """Predators (adversaries) chase prey (good agents) around obstacles."""

    mpe2_name = "simple_tag_v3"
    landmark_range = 0.9

    def __init__(
        self,
        *,
        num_good: int = 1,
        num_adversaries: int = 3,
        num_obstacles: int = 2,
        max_cycles: int = 25,
        continuous_actions: bool = False,
    ):
        self.num_good = check_int("num_good", num_good, 1)
        self.num_adversaries = check_int("num_adversaries", num_adversaries, 1)
        num_obstacles = check_int("num_obstacles", num_obstacles, 0)
        a, g = self.num_adversaries, self.num_good
        n = a + g
        adversary = np.arange(n) < a
        spec = make_world_spec(
            num_agents=n,
            num_landmarks=num_obstacles,
            dim_c=2,
            agent_size=np.where(adversary, 0.075, 0.05),
            agent_accel=np.where(adversary, 3.0, 4.0),
            agent_max_speed=np.where(adversary, 1.0, 1.3),
            landmark_size=0.2,
        )
        others = others_index(n)
        self._others = others
        # per row: the other agents that are prey, for the velocity block
        self._other_prey = [others[i][others[i] >= a] for i in range(n)]
        names = tuple(f"adversary_{i}" for i in range(a)) + tuple(f"agent_{i}" for i in range(g))
        super().__init__(spec, names, num_obstacles, max_cycles, continuous_actions)

    def observe(self, state: MPEState) -> list[jax.Array]:
        n, a = self.num_agents, self.num_adversaries
        pos, vel = state.p_pos[:n], state.p_vel[:n]
        base = jnp.concatenate(
            [vel, pos, rel(state.p_pos[n:], pos), flat(pos[self._others] - pos[:, None, :])],
            axis=1,
        )
        adv_idx = np.stack([self._other_prey[i] for i in range(a)])  # [a, g]
        prey_idx = np.stack([self._other_prey[i] for i in range(a, n)]).reshape(n - a, -1)
        return [
            jnp.concatenate([base[:a], flat(vel[adv_idx])], axis=1),
            jnp.concatenate([base[a:], flat(vel[prey_idx])], axis=1),
        ]

    def agent_rewards(self, state: MPEState) -> jax.Array:
        n, a = self.num_agents, self.num_adversaries
        pos = state.p_pos[:n]
        size = self.spec.size[:n]
        touch = distances(pos[a:], pos[:a]) < jnp.asarray(size[a:, None] + size[None, :a])
        caught = jnp.sum(touch, axis=1).astype(pos.dtype)  # [prey]: predators touching it
        prey = -10.0 * caught - jnp.sum(arena_penalty(jnp.abs(pos[a:])), axis=1)
        predator = jnp.full((a,), 10.0 * jnp.sum(touch).astype(pos.dtype))
        return jnp.concatenate([predator, prey])
