"""``simple_speaker_listener``, as in MPE2's ``simple_speaker_listener_v4``.

Agent 0, the speaker, cannot move and says one of 3 words (``Discrete(3)`` / ``Box(0, 1,
(3,))``); agent 1, the listener, moves silently (``Discrete(5)`` / ``Box(0, 1, (5,))``). The
speaker observes the goal landmark's colour (3); the listener ``[vel, landmark_k - pos,
c_speaker]`` (11). Both get ``-|listener - goal|^2``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from envs.mpe.env import MPEEnv, MPEState, rel
from envs.mpe.physics import make_world_spec

LANDMARK_COLORS = np.array([[0.65, 0.15, 0.15], [0.15, 0.65, 0.15], [0.15, 0.15, 0.65]])


class SimpleSpeakerListener(MPEEnv):
    """A speaker who sees the goal tells a listener who moves."""

    mpe2_name = "simple_speaker_listener_v4"

    def __init__(self, *, max_cycles: int = 25, continuous_actions: bool = False):
        spec = make_world_spec(
            num_agents=2,
            num_landmarks=3,
            dim_c=3,
            agent_size=0.075,
            agent_movable=np.array([False, True]),
            agent_silent=np.array([False, True]),
            agent_collide=False,
            landmark_size=0.04,
            landmark_collide=False,
        )
        super().__init__(spec, ("speaker_0", "listener_0"), 3, max_cycles, continuous_actions)

    def sample_goal(self, key: jax.Array) -> jax.Array:
        goal = jax.random.randint(key, (), 0, 3)
        return jnp.stack([goal, jnp.asarray(-1, goal.dtype)]).astype(jnp.int32)

    def observe(self, state: MPEState) -> list[jax.Array]:
        color = jnp.asarray(LANDMARK_COLORS, state.p_pos.dtype)[state.goal[:1]]
        listener = jnp.concatenate(
            [state.p_vel[1:2], rel(state.p_pos[2:], state.p_pos[1:2]), state.c[:1]], axis=1
        )
        return [color, listener]

    def agent_rewards(self, state: MPEState) -> jax.Array:
        goal = state.p_pos[2 + state.goal[0]]
        dist2 = jnp.sum(jnp.square(state.p_pos[1] - goal))
        return jnp.full((2,), -dist2)
