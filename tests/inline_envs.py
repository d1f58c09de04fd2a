"""Tiny inline environments for contract tests of the loop (not registered)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from envs.core import Box, Discrete, Env


@struct.dataclass
class CounterState:
    time: jax.Array
    position: jax.Array  # [N] float


class CountdownEnv(Env):
    """Two agents, 3 actions; reward 1 per step; episode limit ``max_steps``.

    Terminates (a true end) after ``terminate_at`` steps when ``terminate_at`` is not None,
    otherwise runs into the time limit (truncation). Action 2 is never available, so that
    masks can be checked.
    """

    num_agents = 2

    def __init__(self, max_steps: int = 6, terminate_at: int | None = 3):
        self.max_steps = max_steps
        self.terminate_at = terminate_at

    @property
    def agent_observation_spaces(self):
        return (Box(-jnp.inf, jnp.inf, (3,)),) * 2

    @property
    def agent_action_spaces(self):
        return (Discrete(3),) * 2

    @property
    def state_dim(self) -> int:
        return 3

    def _obs(self, state: CounterState) -> jax.Array:
        t = jnp.full((2, 1), state.time, jnp.float32)
        return jnp.concatenate([t, state.position[:, None], jnp.eye(2)[:, :1]], axis=-1)

    def reset_env(self, key):
        del key
        state = CounterState(time=jnp.int32(0), position=jnp.zeros(2))
        return self._obs(state), state

    def step_env(self, key, state, actions):
        del key
        state = state.replace(time=state.time + 1, position=state.position + actions)
        terminated = (
            jnp.bool_(False) if self.terminate_at is None else state.time >= self.terminate_at
        )
        reward = jnp.float32(1.0)
        return self._obs(state), state, reward, terminated, {"agent_rewards": jnp.ones(2)}

    def global_state(self, state):
        return jnp.concatenate([state.time[None].astype(jnp.float32), state.position])

    def avail_actions(self, state):
        del state
        return jnp.array([[True, True, False], [True, True, False]])


SMALL_NETS = dict(
    hidden_dim=8, transform_hidden=8, mixing_embed_dim=4, hypernet_embed=8, qtran_hidden=8
)


def learner_and_batch(config, env: Env, n_episodes: int = 4):
    """A freshly initialised learner of ``config`` on ``env`` and ``n_episodes`` exploring
    episodes from it: ``-> (algorithm, learner, episodes)``."""
    from ignt_jax.algos import make_algorithm
    from ignt_jax.training.rollout import run_episodes

    algo_fns = make_algorithm(config, env)
    # Jitted: run eagerly, each op of the init and the rollout is compiled on its own (slower).
    learner = jax.jit(algo_fns.init)(jax.random.PRNGKey(0))
    episodes = jax.jit(
        lambda params, key: run_episodes(
            env, algo_fns.act, algo_fns.init_hidden, params, key, n_episodes, jnp.int32(0), True
        )
    )(learner.params, jax.random.PRNGKey(1))
    return algo_fns, learner, episodes
