"""The environment interface shared by every env family (docs/design.md §3).

An environment is an immutable object holding static parameters; its functions are pure and
jittable. Every per-agent quantity has a leading agent axis ``[N, ...]``.

* ``reset(key) -> (obs [N, obs_dim], state)``
* ``step(key, state, actions) -> (obs, state, reward, done, info)`` where ``reward`` is the
  shared team reward (a scalar), ``done = terminated | truncated`` and ``info`` always holds
  ``terminated`` (a true end: bootstrap with 0), ``truncated`` (the time limit: bootstrap from
  the next state) and ``agent_rewards [N]``.
* ``global_state(state) -> [state_dim]`` and ``avail_actions(state) -> [N, n_actions] bool``.

Subclasses write ``reset_env`` / ``step_env`` (template method); :class:`Env` owns the action
checks, the time limit and the flags, and :class:`AutoReset` owns auto-reset.

Agents with different observation or action sizes share one array: each row is zero-padded to
the largest size (``obs_dim``, ``n_actions`` or ``action_dim``), padded action entries are
ignored, padded discrete actions are unavailable, and ``agent_observation_spaces`` /
``agent_action_spaces`` record each agent's true size.

Bad action values inside jit (the one rule, for every env, applied by :meth:`Env.step` before
``step_env`` sees the actions):

* a discrete action outside ``[0, n_i)`` for agent ``i`` is clipped into that range, in the
  array's own integer dtype and only then cast to int32, so an int64 ``2**32`` becomes
  ``n_i - 1``, never wraps to 0 (host arrays are clipped in numpy before JAX sees them);
* a continuous action: NaN becomes 0, then every entry is clipped to its agent's box, so
  ``±inf`` becomes the box's bound (and NaN the point of the box nearest 0); padded entries
  are set to 0. What ``step_env`` receives is always finite and inside the boxes.

Shapes and dtypes are checked when traced, so a wrong shape or dtype is a
``ValueError``/``TypeError`` at the call, never silent broadcasting. The integer rule covers
what ``step`` receives: an int64 host array passed through a caller's own ``jax.jit`` or
``jax.vmap`` is converted to JAX's int32 (without x64) at that boundary, before ``step`` runs,
so clip such input first or pass it to ``step`` directly.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

Array = jax.Array
Info = dict[str, Array]


@dataclass(frozen=True)
class Discrete:
    """``n`` actions, ``0 .. n-1``."""

    n: int
    dtype: Any = jnp.int32

    @property
    def shape(self) -> tuple[int, ...]:
        return ()


@dataclass(frozen=True)
class Box:
    """A box ``[low, high]^shape``."""

    low: float
    high: float
    shape: tuple[int, ...]
    dtype: Any = jnp.float32


Space = Discrete | Box


def clip_discrete(actions: Array | np.ndarray, sizes: np.ndarray) -> Array:
    """``[N]`` integer actions of any integer dtype ``-> [N]`` int32 in ``[0, sizes)``.

    The clip runs in the input's own dtype (its bounds cast to it), numpy for host arrays
    and jnp for JAX arrays, and only the clipped values are cast: casting first would wrap
    an int64 ``2**32`` to 0 and a uint32 ``2**31`` to a negative number.
    """
    xp = jnp if isinstance(actions, jax.Array) else np
    dtype = actions.dtype
    top = np.array([min(int(k) - 1, int(np.iinfo(dtype).max)) for k in sizes], dtype)
    return jnp.asarray(xp.clip(actions, dtype.type(0), top).astype(np.int32))


def clip_continuous(actions: Array, low: np.ndarray, high: np.ndarray, sizes: np.ndarray) -> Array:
    """``[N, D]`` float actions ``->`` finite actions inside each agent's box.

    NaN -> 0, then clip to ``[low, high]`` (``[N, 1]`` each), so ``±inf`` -> the bound; the
    entries past agent ``i``'s width ``sizes[i]`` (padding) -> 0.
    """
    # nan_to_num also maps ±inf to ±max float, which the clip then takes to a finite bound
    finite = jnp.nan_to_num(actions, nan=0.0)
    clipped = jnp.clip(finite, low.astype(finite.dtype), high.astype(finite.dtype))
    valid = np.arange(actions.shape[-1])[None, :] < sizes[:, None]
    return jnp.where(valid, clipped, jnp.zeros((), finite.dtype))


class Env(abc.ABC):
    """Base of every environment: subclasses implement the ``*_env`` methods and the spaces.

    Subclass contract:
      * ``num_agents``, ``max_steps`` (episode limit), ``agent_observation_spaces`` and
        ``agent_action_spaces`` (tuples with one space per agent), ``state_dim``;
      * state objects carry an integer ``time`` field: the number of steps taken;
      * ``reset_env(key) -> (obs, state)``;
      * ``step_env(key, state, actions) -> (obs, state, reward, terminated, info)`` with
        ``info["agent_rewards"]``; ``state.time`` is advanced by the subclass;
      * ``global_state(state)`` and ``avail_actions(state)``.
    """

    num_agents: int
    max_steps: int

    # ----- spaces -------------------------------------------------------------------------
    @property
    @abc.abstractmethod
    def agent_observation_spaces(self) -> tuple[Box, ...]: ...

    @property
    @abc.abstractmethod
    def agent_action_spaces(self) -> tuple[Space, ...]: ...

    @property
    @abc.abstractmethod
    def state_dim(self) -> int: ...

    @property
    def obs_dim(self) -> int:
        """Width of the padded observation rows."""
        return max(s.shape[0] for s in self.agent_observation_spaces)

    @property
    def discrete(self) -> bool:
        return isinstance(self.agent_action_spaces[0], Discrete)

    @property
    def n_actions(self) -> int:
        """Width of the padded discrete action set (``avail_actions``' last axis)."""
        if not self.discrete:
            raise AttributeError(f"{type(self).__name__} has continuous actions: use action_dim")
        return max(s.n for s in self.agent_action_spaces)

    @property
    def action_dim(self) -> int:
        """Width of the padded continuous action rows."""
        if self.discrete:
            raise AttributeError(f"{type(self).__name__} has discrete actions: use n_actions")
        return max(s.shape[0] for s in self.agent_action_spaces)

    @property
    def action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low [N, 1], high [N, 1])`` float32: each agent's continuous action box."""
        if self.discrete:
            raise AttributeError(f"{type(self).__name__} has discrete actions: no action box")
        spaces = self.agent_action_spaces
        low = np.array([[s.low] for s in spaces], np.float32)
        return low, np.array([[s.high] for s in spaces], np.float32)

    @property
    def action_sizes(self) -> np.ndarray:
        """Each agent's true action count (discrete) or action width (continuous): ``[N]``."""
        return np.array(
            [s.n if isinstance(s, Discrete) else s.shape[0] for s in self.agent_action_spaces],
            dtype=np.int32,
        )

    # ----- the pure functions -------------------------------------------------------------
    def reset(self, key: Array) -> tuple[Array, Any]:
        """``-> (obs [N, obs_dim], state)``."""
        return self.reset_env(key)

    def step(self, key: Array, state: Any, actions: Array) -> tuple[Array, Any, Array, Array, Info]:
        """One step: ``-> (obs, state, reward, done, info)``; flags as in the module doc."""
        actions = self.check_actions(actions)
        obs, next_state, reward, terminated, info = self.step_env(key, state, actions)
        terminated = jnp.asarray(terminated, jnp.bool_)
        truncated = (next_state.time >= self.max_steps) & ~terminated
        done = terminated | truncated
        info = {**info, "terminated": terminated, "truncated": truncated}
        return obs, next_state, jnp.asarray(reward, jnp.float32), done, info

    def check_actions(self, actions: Array) -> Array:
        """Check shape and dtype (at trace time) and apply the bad-value rule (module doc)."""
        if not isinstance(actions, jax.Array):  # host input keeps its dtype until clipped
            actions = np.asarray(actions)
        n, name = self.num_agents, type(self).__name__
        if self.discrete:
            if actions.shape != (n,):
                raise ValueError(
                    f"{name}: discrete actions must have shape ({n},), got {actions.shape}"
                )
            if not np.issubdtype(actions.dtype, np.integer):
                raise TypeError(f"{name}: discrete actions must be integers, got {actions.dtype}")
            return clip_discrete(actions, self.action_sizes)
        if actions.shape != (n, self.action_dim):
            raise ValueError(
                f"{name}: continuous actions must have shape ({n}, {self.action_dim}), "
                f"got {actions.shape}"
            )
        if not np.issubdtype(actions.dtype, np.floating):
            raise TypeError(f"{name}: continuous actions must be floats, got {actions.dtype}")
        low, high = self.action_bounds
        return clip_continuous(jnp.asarray(actions), low, high, self.action_sizes)

    @abc.abstractmethod
    def reset_env(self, key: Array) -> tuple[Array, Any]: ...

    @abc.abstractmethod
    def step_env(
        self, key: Array, state: Any, actions: Array
    ) -> tuple[Array, Any, Array, Array, Info]: ...

    @abc.abstractmethod
    def global_state(self, state: Any) -> Array: ...

    def avail_actions(self, state: Any) -> Array:
        """``[N, n_actions] bool``: by default every agent's true actions, padding masked.

        Continuous-action envs have nothing to mask: ``[N, 1]`` all True.
        """
        del state
        if not self.discrete:
            return jnp.ones((self.num_agents, 1), jnp.bool_)
        return jnp.arange(self.n_actions)[None, :] < jnp.asarray(self.action_sizes)[:, None]

    def sample_actions(self, key: Array, state: Any) -> Array:
        """Uniformly random valid actions (a random policy), ``[N]`` or ``[N, action_dim]``."""
        if self.discrete:
            logits = jnp.where(self.avail_actions(state), 0.0, -jnp.inf)
            return jax.random.categorical(key, logits, axis=-1).astype(jnp.int32)
        lows, highs = self.action_bounds
        u = jax.random.uniform(key, (self.num_agents, self.action_dim))
        valid = jnp.arange(self.action_dim)[None, :] < jnp.asarray(self.action_sizes)[:, None]
        return jnp.where(valid, lows + (highs - lows) * u, 0.0)


class AutoReset:
    """Wraps an env so that ``step`` resets finished episodes.

    When ``done``, the returned observation and state are those of a fresh episode, and
    ``info["final_obs"]``, ``info["final_global_state"]`` and ``info["final_avail_actions"]``
    hold the true last observation, global state and action mask of the finished one (on
    steps that are not done they equal the returned ones). Everything else is delegated.
    """

    def __init__(self, env: Env):
        self.env = env

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)

    def reset(self, key: Array) -> tuple[Array, Any]:
        return self.env.reset(key)

    def step(self, key: Array, state: Any, actions: Array) -> tuple[Array, Any, Array, Array, Info]:
        key_step, key_reset = jax.random.split(key)
        obs, next_state, reward, done, info = self.env.step(key_step, state, actions)
        reset_obs, reset_state = self.env.reset(key_reset)
        info = {
            **info,
            "final_obs": obs,
            "final_global_state": self.env.global_state(next_state),
            "final_avail_actions": self.env.avail_actions(next_state),
        }
        state_out = jax.tree.map(lambda r, s: jnp.where(done, r, s), reset_state, next_state)
        obs_out = jnp.where(done, reset_obs, obs)
        return obs_out, state_out, reward, done, info


def others_index(n: int) -> np.ndarray:
    """``[n, n-1]`` static indices: row ``i`` lists every ``j != i`` in increasing order (each
    agent's view of the others, in MPE's and SMAC's observations)."""
    rows = [[j for j in range(n) if j != i] for i in range(n)]
    return np.array(rows, dtype=np.int32).reshape(n, max(n - 1, 0))
