"""``simple_reference``, as in MPE2's ``simple_reference_v3``.

Two speaking agents (``dim_c = 10``, so ``Discrete(50)`` = 5 moves x 10 words, or
``Box(0, 1, (15,))``) and three coloured landmarks. Agent ``i`` knows the colour of the landmark
``goal_i`` that the *other* agent should reach and observes ``[vel_i, landmark_k - pos_i,
colour(goal_i), c_other]`` (21). Its own reward is ``r_i = -|pos_other - landmark_{goal_i}|``,
blended as ``(1 - local_ratio) * mean(r) + local_ratio * r_i``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from envs.mpe.env import MPEEnv, MPEState, check_ratio, rel
from envs.mpe.physics import make_world_spec

LANDMARK_COLORS = np.array([[0.75, 0.25, 0.25], [0.25, 0.75, 0.25], [0.25, 0.25, 0.75]])


class SimpleReference(MPEEnv):
    """Two agents, each guiding the other to a landmark only it knows."""

    mpe2_name = "simple_reference_v3"

    def __init__(
        self, *, local_ratio: float = 0.5, max_cycles: int = 25, continuous_actions: bool = False
    ):
        self.local_ratio = check_ratio("local_ratio", local_ratio)
        spec = make_world_spec(
            num_agents=2,
            num_landmarks=3,
            dim_c=10,
            agent_size=0.05,
            agent_silent=False,
            agent_collide=False,
            landmark_collide=False,
        )
        super().__init__(spec, ("agent_0", "agent_1"), 3, max_cycles, continuous_actions)

    def sample_goal(self, key: jax.Array) -> jax.Array:
        return jax.random.randint(key, (2,), 0, 3).astype(jnp.int32)

    def observe(self, state: MPEState) -> list[jax.Array]:
        pos, vel = state.p_pos[:2], state.p_vel[:2]
        color = jnp.asarray(LANDMARK_COLORS, pos.dtype)[state.goal]
        other_c = state.c[::-1]
        return [jnp.concatenate([vel, rel(state.p_pos[2:], pos), color, other_c], axis=1)]

    def agent_rewards(self, state: MPEState) -> jax.Array:
        other_pos = state.p_pos[1::-1]  # agent i's goal_a is the other agent
        target = state.p_pos[2 + state.goal]
        r = -jnp.sqrt(jnp.sum(jnp.square(other_pos - target), axis=-1))
        g = (r[0] + r[1]) / 2
        return g * (1 - self.local_ratio) + r * self.local_ratio
