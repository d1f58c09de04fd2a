"""A host-side PettingZoo ``ParallelEnv`` over any of our envs (DESIGN.md section 3).

Agent names come from ``env.agent_names`` when the env has them (MPE2's names for MPE), else
``agent_0 .. agent_{N-1}``. Spaces are gymnasium spaces at each agent's true size (padding
removed); observations are float32 numpy arrays; actions are dicts of ints (discrete) or
arrays (continuous), padded back into our layout. Every agent terminates or truncates
together (our envs end episodes for the whole team), after which ``agents`` is empty.
``infos[agent]["action_mask"]`` is the agent's ``avail_actions`` row (discrete envs);
``state()`` is the env's ``global_state``.
"""

from __future__ import annotations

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
        env = self.env
        if env.discrete:
            return np.array([int(actions[a]) for a in self.possible_agents], np.int32)
        out = np.zeros((env.num_agents, env.action_dim), np.float32)
        for i, a in enumerate(self.possible_agents):
            act = np.asarray(actions[a], np.float32).reshape(-1)
            out[i, : act.shape[0]] = act
        return out

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("step() called after the episode ended: call reset()")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"missing actions for {missing}")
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
