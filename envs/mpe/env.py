"""The MPE base env: state, reset, step and spaces shared by every scenario.

A scenario subclass gives the world (:class:`~envs.mpe.physics.WorldSpec`), MPE2's agent
names, its reset ranges and goal sampling, and two pure functions of the state:
``observe(state) -> groups`` and ``agent_rewards(state) -> [N]``. ``observe`` returns a list
of ``[n_g, d_g]`` arrays, one per contiguous block of agents that share an observation layout
(agents in MPE2's order); the base pads them into one ``[N, obs_dim]`` float32 array.

Reward conventions (all scenarios):
  * ``info["agent_rewards"] [N]`` are MPE2's per-agent rewards (``local_ratio`` blending
    included), in the state's float dtype;
  * ``reward`` (the scalar) is their sum over all agents. For the cooperative scenarios it is
    the team return; for the competitive ones (tag, adversary, push) it is only a summary: use
    ``agent_rewards`` or a cooperative view (``envs.mpe.views``).
``global_state(state)`` is MPE2's ``env.state()``: every agent's observation at its true size,
concatenated in agent order. No scenario terminates early; episodes end by truncation after
``max_cycles`` steps (MPE2's 25 by default).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs.core import Box, Discrete, Env
from envs.mpe import actions as mpe_actions
from envs.mpe.physics import DIM_P, WorldSpec, world_step


@struct.dataclass
class MPEState:
    """The world: entities are agents then landmarks (MPE2's ``world.entities``).

    ``p_pos, p_vel``: ``[E, 2]``; ``c``: ``[N, dim_c]`` the agents' current utterances;
    ``goal``: ``[N] int32`` each agent's goal landmark index (-1 where a scenario has none);
    ``time``: steps taken in this episode.
    """

    p_pos: jax.Array
    p_vel: jax.Array
    c: jax.Array
    goal: jax.Array
    time: jax.Array


# ----- parameter validation (shared by the scenario constructors) --------------------------
def check_int(name: str, value: Any, minimum: int) -> int:
    """``value`` as an int ``>= minimum``, else a ``ValueError`` naming the parameter."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value}")
    return int(value)


def check_ratio(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise ValueError(f"{name} must be a number in [0, 1], got {value!r}")
    if not 0.0 <= float(value) <= 1.0:
        raise ValueError(f"{name} must be a number in [0, 1], got {value}")
    return float(value)


def check_bool(name: str, value: Any) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def check_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}")
    return value


# ----- small array helpers ---------------------------------------------------------------
def rel(targets: jax.Array, origins: jax.Array) -> jax.Array:
    """``targets [K, 2]`` relative to each of ``origins [M, 2]``: ``[M, K * 2]``."""
    return (targets[None, :, :] - origins[:, None, :]).reshape(origins.shape[0], -1)


def distances(a: jax.Array, b: jax.Array) -> jax.Array:
    """``[M, 2], [K, 2] -> [M, K]`` Euclidean distances, computed as MPE2 does."""
    return jnp.sqrt(jnp.sum(jnp.square(a[:, None, :] - b[None, :, :]), axis=-1))


def flat(x: jax.Array) -> jax.Array:
    """``[M, K, d] -> [M, K * d]``."""
    return x.reshape(x.shape[0], -1)


class MPEEnv(Env):
    """Base of the MPE scenarios; see the module docstring for the conventions."""

    mpe2_name: str = ""  # the MPE2 module, e.g. "simple_spread_v3"
    agent_range: float = 1.0  # agents start uniform in [-r, r]^2
    landmark_range: float = 1.0

    def __init__(
        self,
        spec: WorldSpec,
        agent_names: tuple[str, ...],
        num_landmarks: int,
        max_cycles: int,
        continuous_actions: bool,
    ):
        self.spec = spec
        self.agent_names = tuple(agent_names)
        self.num_agents = spec.num_agents
        self.num_landmarks = num_landmarks
        self.max_steps = check_int("max_cycles", max_cycles, 1)
        self.continuous_actions = check_bool("continuous_actions", continuous_actions)
        self._action_spaces = mpe_actions.action_spaces(spec, self.continuous_actions)
        sizes = self._observation_sizes()
        self._obs_spaces = tuple(Box(-np.inf, np.inf, (d,)) for d in sizes)

    # ----- what a scenario provides -------------------------------------------------------
    def sample_goal(self, key: jax.Array) -> jax.Array:
        """``[N] int32`` goal landmark per agent; scenarios without goals keep -1."""
        del key
        return jnp.full((self.num_agents,), -1, jnp.int32)

    def observe(self, state: MPEState) -> list[jax.Array]:
        raise NotImplementedError

    def agent_rewards(self, state: MPEState) -> jax.Array:
        raise NotImplementedError

    # ----- spaces -------------------------------------------------------------------------
    @property
    def agent_observation_spaces(self) -> tuple[Box, ...]:
        return self._obs_spaces

    @property
    def agent_action_spaces(self) -> tuple[Discrete | Box, ...]:
        return self._action_spaces

    @property
    def state_dim(self) -> int:
        return int(sum(s.shape[0] for s in self._obs_spaces))

    def _observation_sizes(self) -> list[int]:
        dummy = self.initial_state(jax.random.PRNGKey(0))
        groups = jax.eval_shape(self.observe, dummy)
        return [g.shape[1] for g in groups for _ in range(g.shape[0])]

    # ----- the pure functions -------------------------------------------------------------
    def initial_state(self, key: jax.Array) -> MPEState:
        """A fresh episode's world, drawn from the scenario's MPE2 reset ranges."""
        k_agent, k_land, k_goal = jax.random.split(key, 3)
        n, m = self.num_agents, self.num_landmarks
        agents = jax.random.uniform(
            k_agent, (n, DIM_P), minval=-self.agent_range, maxval=self.agent_range
        )
        landmarks = jax.random.uniform(
            k_land, (m, DIM_P), minval=-self.landmark_range, maxval=self.landmark_range
        )
        p_pos = jnp.concatenate([agents, landmarks.astype(agents.dtype)], axis=0)
        return MPEState(
            p_pos=p_pos,
            p_vel=jnp.zeros_like(p_pos),
            c=jnp.zeros((n, self.spec.dim_c), p_pos.dtype),
            goal=self.sample_goal(k_goal),
            time=jnp.zeros((), jnp.int32),
        )

    def reset_env(self, key: jax.Array) -> tuple[jax.Array, MPEState]:
        state = self.initial_state(key)
        return self.observations(state), state

    def decode_actions(self, actions: jax.Array, dtype) -> tuple[jax.Array, jax.Array]:
        """``actions`` (checked) ``-> (u [N, 2], c [N, dim_c])``, MPE2's layouts."""
        if self.continuous_actions:
            return mpe_actions.decode_continuous(self.spec, actions, dtype)
        return mpe_actions.decode_discrete(self.spec, actions, dtype)

    def step_env(self, key, state: MPEState, actions: jax.Array):
        del key  # MPE2's scenarios here are deterministic given the actions
        u, c = self.decode_actions(actions, state.p_pos.dtype)
        p_pos, p_vel = world_step(self.spec, state.p_pos, state.p_vel, u)
        state = state.replace(p_pos=p_pos, p_vel=p_vel, c=c, time=state.time + 1)
        agent_rewards = self.agent_rewards(state)
        obs = self.observations(state)
        terminated = jnp.zeros((), jnp.bool_)
        return obs, state, jnp.sum(agent_rewards), terminated, {"agent_rewards": agent_rewards}

    def observations(self, state: MPEState) -> jax.Array:
        """``[N, obs_dim]`` float32, each row zero-padded to the widest observation."""
        width = self.obs_dim
        rows = [jnp.pad(g, ((0, 0), (0, width - g.shape[1]))) for g in self.observe(state)]
        return jnp.concatenate(rows, axis=0).astype(jnp.float32)

    def global_state(self, state: MPEState) -> jax.Array:
        """``[state_dim]`` float32: all agents' true-size observations, in agent order."""
        return jnp.concatenate([g.reshape(-1) for g in self.observe(state)]).astype(jnp.float32)
