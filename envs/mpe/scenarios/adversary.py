"""``simple_adversary`` (Physical Deception), as in MPE2's ``simple_adversary_v3``.

One adversary, then ``N`` good agents (all radius 0.15, no collisions), and ``N`` landmarks
(radius 0.08), one of which is the goal. Good agents observe ``[goal - pos_i, landmark_k -
pos_i, pos_j - pos_i (j != i)]`` (``2 + 4N``); the adversary, who does not know the goal,
observes ``[landmark_k - pos_0, pos_j - pos_0]`` (``4N``). Rewards: the adversary gets
``-|adv - goal|``; every good agent gets ``-min_good |good - goal| + |adv - goal|``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.core import others_index
from envs.mpe.env import MPEEnv, MPEState, check_int, flat, rel
from envs.mpe.physics import make_world_spec


def goal_distances(state: MPEState, n_agents: int) -> jax.Array:
    """``[N]`` each agent's distance to its goal landmark."""
    goal_pos = state.p_pos[n_agents + state.goal]
    return jnp.sqrt(jnp.sum(jnp.square(state.p_pos[:n_agents] - goal_pos), axis=-1))


class SimpleAdversary(MPEEnv):
    """Physical Deception: ``N`` good agents hide the goal from one adversary."""

    mpe2_name = "simple_adversary_v3"

    def __init__(self, *, N: int = 2, max_cycles: int = 25, continuous_actions: bool = False):
        self.N = check_int("N", N, 1)
        n = self.N + 1
        self._others = others_index(n)
        spec = make_world_spec(
            num_agents=n,
            num_landmarks=self.N,
            dim_c=2,
            agent_size=0.15,
            agent_collide=False,
            landmark_size=0.08,
            landmark_collide=False,
        )
        names = ("adversary_0", *(f"agent_{i}" for i in range(self.N)))
        super().__init__(spec, names, self.N, max_cycles, continuous_actions)

    def sample_goal(self, key: jax.Array) -> jax.Array:
        goal = jax.random.randint(key, (), 0, self.num_landmarks)
        return jnp.full((self.num_agents,), goal, jnp.int32)

    def observe(self, state: MPEState) -> list[jax.Array]:
        n = self.num_agents
        pos = state.p_pos[:n]
        common = jnp.concatenate(
            [rel(state.p_pos[n:], pos), flat(pos[self._others] - pos[:, None, :])], axis=1
        )
        goal_rel = state.p_pos[n + state.goal[1:]] - pos[1:]
        return [common[:1], jnp.concatenate([goal_rel, common[1:]], axis=1)]

    def agent_rewards(self, state: MPEState) -> jax.Array:
        d = goal_distances(state, self.num_agents)
        good = -jnp.min(d[1:]) + d[0]
        return jnp.concatenate([-d[:1], jnp.full((self.N,), good)])
