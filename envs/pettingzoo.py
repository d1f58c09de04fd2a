"""A host-side PettingZoo ``ParallelEnv`` over any of our envs (docs/design.md §3).

Agent names come from ``env.agent_names`` when the env has them (MPE2's names for MPE), else
``agent_0 .. agent_{N-1}``. Spaces are gymnasium spaces at each agent's true size (padding
removed); observations are float32 numpy arrays; actions are dicts of ints (discrete) or
arrays (continuous), padded back into our layout. Every agent terminates or truncates
together (our envs end episodes for the whole team), after which ``agents`` is empty.
``infos[agent]["action_mask"]`` is the agent's ``avail_actions`` row (discrete envs);
``state()`` is the env's ``global_state``.

Actions are checked on the host against the agents' spaces, as MPE2 wraps its envs (mpe2
1.1.1 ``mpe2/_mpe_utils/simple_env.py`` lines 28-31: PettingZoo's
``AssertOutOfBoundsWrapper`` for discrete actions, ``ClipOutOfBoundsWrapper`` for continuous
ones), with a ``ValueError`` naming the agent, the action and the space, not an assertion:

* discrete: the action must be in the ``Discrete`` space (``space.contains``): ``99``, ``-1``,
  ``2.7`` or ``"1"`` for ``Discrete(5)`` raise, nothing is coerced;
* continuous: a wrong shape, a non-numeric array or any NaN raises; finite or infinite values
  outside the box are clipped to it with a warning (PettingZoo 1.28
  ``pettingzoo/utils/wrappers/clip_out_of_bounds.py`` lines 103-115, ``_clip_action``);
* an action for an agent that is not live, or a missing one, raises.
"""

from __future__ import annotations

import warnings
from typing import Any, ClassVar

import gymnasium
import jax
import numpy as np
from pettingzoo import ParallelEnv

from envs.core import Discrete, Env


def _gym_space(space) -> gymnasium.Space:
    if isinstance(space, Discrete):
        return gymnasium.spaces.Discrete(space.n)
    return gymnasium.spaces.Box(
        low=np.float32(space.low), high=np.float32(space.high), shape=space.shape, dtype=np.float32
    )


def check_discrete(agent: str, action: Any, space: gymnasium.spaces.Discrete) -> int:
    """``action`` as an int if ``space`` contains it, else a ``ValueError``."""
    if not space.contains(action):
        raise ValueError(
            f"action {action!r} ({type(action).__name__}) for {agent!r} is not in its action "
            f"space {space}: give an integer in [0, {space.n})"
        )
    return int(action)


def check_box(agent: str, action: Any, space: gymnasium.spaces.Box) -> np.ndarray:
    """``action`` as a float32 array of ``space``'s shape, clipped into the box (with a
    warning); a wrong shape, a non-numeric array or a NaN is a ``ValueError``."""
    arr = np.asarray(action)
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"action for {agent!r} must be numeric, got {arr.dtype} {action!r}")
    if arr.shape != space.shape:
        raise ValueError(
            f"action for {agent!r} must have shape {space.shape} ({space}), got {arr.shape}"
        )
    arr = arr.astype(np.float32)
    if np.isnan(arr).any():
        raise ValueError(f"action for {agent!r} contains NaN: {action!r}")
    if not space.contains(arr):
        warnings.warn(
            f"action for {agent!r} is outside {space}: clipped to it", RuntimeWarning, stacklevel=4
        )
        arr = np.clip(arr, space.low, space.high)
    return arr


class ParallelEnvAdapter(ParallelEnv):
    """``ParallelEnvAdapter(env, seed=0)``: steps ``env`` with jitted reset/step on the host."""

    metadata: ClassVar[dict] = {"name": "ignt_jax_env", "render_modes": []}

    def __init__(self, env: Env, seed: int = 0):
        self.env = env
        names = getattr(env, "agent_names", None)
        self.possible_agents = list(names or (f"agent_{i}" for i in range(env.num_agents)))
        self.agents: list[str] = []
        self.observation_spaces = {
            a: gymnasium.spaces.Box(-np.inf, np.inf, s.shape, np.float32)
            for a, s in zip(self.possible_agents, env.agent_observation_spaces)
        }
        self.action_spaces = {
            a: _gym_space(s) for a, s in zip(self.possible_agents, env.agent_action_spaces)
        }
        self._obs_sizes = [s.shape[0] for s in env.agent_observation_spaces]
        self._key = jax.random.PRNGKey(seed)
        self._reset = jax.jit(env.reset)
        self._step = jax.jit(env.step)
        self._avail = jax.jit(env.avail_actions)
        self._global_state = jax.jit(env.global_state)
        self._state = None

    def observation_space(self, agent: str) -> gymnasium.Space:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.Space:
        return self.action_spaces[agent]

    def _next_key(self) -> jax.Array:
        self._key, key = jax.random.split(self._key)
        return key

    def _obs_dict(self, obs) -> dict[str, np.ndarray]:
        obs = np.asarray(obs, np.float32)
        return {a: obs[i, : self._obs_sizes[i]].copy() for i, a in enumerate(self.possible_agents)}

    def _infos(self) -> dict[str, dict]:
        infos: dict[str, dict] = {a: {} for a in self.possible_agents}
        if self.env.discrete:
            avail = np.asarray(self._avail(self._state))
            for i, a in enumerate(self.possible_agents):
                infos[a]["action_mask"] = avail[i, : self.action_spaces[a].n].astype(np.int8)
        return infos

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._key = jax.random.PRNGKey(seed)
        obs, self._state = self._reset(self._next_key())
        self.agents = self.possible_agents[:]
        return self._obs_dict(obs), self._infos()

    def _actions_array(self, actions: dict[str, Any]) -> np.ndarray:
        """Check every agent's action against its space (module doc), then pad into ours."""
        env = self.env
        if env.discrete:
            return np.array(
                [
                    check_discrete(a, actions[a], self.action_spaces[a])
                    for a in self.possible_agents
                ],
                np.int32,
            )
        out = np.zeros((env.num_agents, env.action_dim), np.float32)
        for i, a in enumerate(self.possible_agents):
            act = check_box(a, actions[a], self.action_spaces[a]).reshape(-1)
            out[i, : act.shape[0]] = act
        return out

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("step() called after the episode ended: call reset()")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"missing actions for {missing}")
        unknown = [a for a in actions if a not in self.agents]
        if unknown:
            raise ValueError(f"actions for agents that are not live: {unknown}")
        obs, self._state, _, _, info = self._step(
            self._next_key(), self._state, self._actions_array(actions)
        )
        agent_rewards = np.asarray(info["agent_rewards"], np.float64)
        terminated, truncated = bool(info["terminated"]), bool(info["truncated"])
        rewards = {a: float(agent_rewards[i]) for i, a in enumerate(self.possible_agents)}
        terms = dict.fromkeys(self.possible_agents, terminated)
        truncs = dict.fromkeys(self.possible_agents, truncated)
        infos = self._infos()
        observations = self._obs_dict(obs)
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terms, truncs, infos

    def state(self) -> np.ndarray:
        return np.asarray(self._global_state(self._state), np.float32)

    def render(self) -> None:
        return None

    def close(self) -> None:
        return None
