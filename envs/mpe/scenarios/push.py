"""``simple_push``, as in MPE2's ``simple_push_v3``.

An adversary (agent 0) and a good agent (agent 1), both colliding (radius 0.05), and two
landmarks, one of which is the goal. The good agent observes ``[vel, goal - pos, own colour
(marks the goal), landmark_k - pos, landmark colours, adv - pos]`` (19); the adversary
``[vel, landmark_k - pos, good - pos]`` (8). Rewards: the good agent ``-|good - goal|``; the
adversary ``|good - goal| - |adv - goal|``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from envs.mpe.env import MPEEnv, MPEState, rel
from envs.mpe.physics import make_world_spec

LANDMARK_COLORS = np.array([[0.1, 0.1 + 0.8, 0.1], [0.1, 0.1, 0.1 + 0.8]])


class SimplePush(MPEEnv):
    """A good agent goes to the goal; the adversary pushes it away."""

    mpe2_name = "simple_push_v3"

    def __init__(self, *, max_cycles: int = 25, continuous_actions: bool = False):
        spec = make_world_spec(
            num_agents=2,
            num_landmarks=2,
            dim_c=2,
            agent_size=0.05,
            agent_collide=True,
            landmark_collide=False,
        )
        super().__init__(spec, ("adversary_0", "agent_0"), 2, max_cycles, continuous_actions)

    def sample_goal(self, key: jax.Array) -> jax.Array:
        goal = jax.random.randint(key, (), 0, 2)
        return jnp.full((2,), goal, jnp.int32)

    def observe(self, state: MPEState) -> list[jax.Array]:
        pos, vel = state.p_pos[:2], state.p_vel[:2]
        dtype = pos.dtype
        goal = state.goal[1]
        own_color = jnp.full((3,), 0.25, dtype).at[goal + 1].add(0.5)
        landmarks = rel(state.p_pos[2:], pos)  # [2, 4]
        good = jnp.concatenate(
            [
                vel[1],
                state.p_pos[2 + goal] - pos[1],
                own_color,
                landmarks[1],
                jnp.asarray(LANDMARK_COLORS.reshape(-1), dtype),
                pos[0] - pos[1],
            ]
        )
        adversary = jnp.concatenate([vel[0], landmarks[0], pos[1] - pos[0]])
        return [adversary[None], good[None]]

    def agent_rewards(self, state: MPEState) -> jax.Array:
        goal_pos = state.p_pos[2 + state.goal]
        d = jnp.sqrt(jnp.sum(jnp.square(state.p_pos[:2] - goal_pos), axis=-1))
        return jnp.stack([d[1] - d[0], -d[1]])
