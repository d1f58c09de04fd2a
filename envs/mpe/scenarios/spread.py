"""``simple_spread`` (Cooperative Navigation), as in MPE2's ``simple_spread_v3``.

N agents (radius 0.15, colliding, silent) and N landmarks (not colliding), all starting
uniform in ``[-1, 1]^2``. Agent ``i`` observes ``[vel_i, pos_i, landmark_k - pos_i (k < N),
pos_j - pos_i (j != i), c_j (j != i)]``: ``4 + 2N + 2(N-1) + 2(N-1)`` values (``c_j`` are the
silent agents' zero utterances, ``dim_c = 2``). Agent ``i``'s reward is
``(1 - local_ratio) * G + local_ratio * L_i`` with the global ``G = -sum_k min_j |p_j - l_k|``
and the local ``L_i = -#{j != i : |p_i - p_j| < 0.3}``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.core import others_index
from envs.mpe.env import (
    MPEEnv,
    MPEState,
    check_int,
    check_ratio,
    distances,
    flat,
    rel,
)
from envs.mpe.physics import make_world_spec


class SimpleSpread(MPEEnv):
    """Cooperative Navigation with ``N`` agents and ``N`` landmarks."""

    mpe2_name = "simple_spread_v3"

    def __init__(
        self,
        *,
        N: int = 3,
        local_ratio: float = 0.5,
        max_cycles: int = 25,
        continuous_actions: bool = False,
    ):
        n = check_int("N", N, 1)
        self.local_ratio = check_ratio("local_ratio", local_ratio)
        self._others = others_index(n)
        spec = make_world_spec(
            num_agents=n,
            num_landmarks=n,
            dim_c=2,
            agent_size=0.15,
            landmark_size=0.05,
            agent_collide=True,
            landmark_collide=False,
        )
        names = tuple(f"agent_{i}" for i in range(n))
        super().__init__(spec, names, n, max_cycles, continuous_actions)

    def observe(self, state: MPEState) -> list[jax.Array]:
        n = self.num_agents
        pos, vel = state.p_pos[:n], state.p_vel[:n]
        landmarks = state.p_pos[n:]
        other_pos = flat(pos[self._others] - pos[:, None, :])
        other_c = flat(state.c[self._others])
        return [jnp.concatenate([vel, pos, rel(landmarks, pos), other_pos, other_c], axis=1)]

    def global_reward(self, state: MPEState) -> jax.Array:
        n = self.num_agents
        d = distances(state.p_pos[:n], state.p_pos[n:])  # [agents, landmarks]
        return -jnp.sum(jnp.min(d, axis=0))

    def agent_rewards(self, state: MPEState) -> jax.Array:
        n = self.num_agents
        pos = state.p_pos[:n]
        size = self.spec.size[:n]
        hit = distances(pos, pos) < jnp.asarray(size[:, None] + size[None, :], pos.dtype)
        hit = hit & ~jnp.eye(n, dtype=bool)
        local = -jnp.sum(hit, axis=1).astype(pos.dtype)
        g = self.global_reward(state)
        return g * (1 - self.local_ratio) + local * self.local_ratio
