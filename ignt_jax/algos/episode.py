"""The replayed data an algorithm learns from: fixed-length episodes with padding masks.

The training loop records :class:`Episode` batches (``ignt_jax.training.rollout``), stores and
samples them (``ignt_jax.training.buffer``); an algorithm's ``update`` reads them. The record
lives here, beside the algorithms, so that they depend on the data's shape and not on the loop.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from envs.core import Env

Array = jax.Array


@struct.dataclass
class Episode:
    """One fixed-length episode (``T`` = the env's episode limit); leading batch axes allowed.

    A step ``t`` is real while ``mask[t]``; after the episode ends the env is frozen, its
    observations repeat and every later step is padding.
    """

    obs: Array  # [T+1, N, obs_dim]; obs[t+1] follows actions[t]
    state: Array  # [T+1, state_dim] global state
    avail: Array  # [T+1, N, n_actions] bool (all True, width 1, for continuous actions)
    actions: Array  # [T, N] int32, or [T, N, action_dim] pre-squash samples
    action_inputs: Array  # [T, N, A]: one-hot (discrete) or squashed (continuous) actions
    reward: Array  # [T] team reward, 0 on padding
    terminated: Array  # [T] bool: a true end at step t (no bootstrap)
    mask: Array  # [T] bool: step t is a real transition
    won: Array  # [] bool: the episode was won (False where the env has no notion of it)

    @property
    def episode_return(self) -> Array:
        return jnp.sum(self.reward * self.mask, axis=-1)

    @property
    def length(self) -> Array:
        return jnp.sum(self.mask, axis=-1)


def action_input_dim(env: Env) -> int:
    """Width ``A`` of ``Episode.action_inputs`` (the last-action part of the agent input):
    one-hot over the actions (discrete) or the action vector (continuous)."""
    return env.n_actions if env.discrete else env.action_dim


def time_major(episodes: Episode) -> Episode:
    """``[B, T, ...] -> [T, B, ...]`` for every per-step leaf (``won`` stays ``[B]``)."""
    return jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1) if x.ndim >= 2 else x, episodes)
