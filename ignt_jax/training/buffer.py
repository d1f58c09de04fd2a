"""Episode replay (PyMARL's episode buffer): fixed-length episodes with padding masks.

Episodes (:class:`ignt_jax.algos.episode.Episode`) are stored batch-major, ``[capacity, T(+1),
...]``; the learner transposes a sampled batch to time-major for the recurrent unroll. Capacity
is counted in episodes.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from ignt_jax.algos.episode import Episode

Array = jax.Array


@struct.dataclass
class EpisodeBuffer:
    """A ring buffer of episodes; ``size`` counts the filled slots."""

    data: Episode  # every leaf [capacity, ...]
    insert_pos: Array  # [] int32
    size: Array  # [] int32

    @property
    def capacity(self) -> int:
        return self.data.reward.shape[0]


def buffer_init(example: Episode, capacity: int) -> EpisodeBuffer:
    """An empty buffer shaped like ``example`` (one episode, no batch axis)."""
    data = jax.tree.map(lambda x: jnp.zeros((capacity, *x.shape), x.dtype), example)
    return EpisodeBuffer(data=data, insert_pos=jnp.int32(0), size=jnp.int32(0))


def buffer_add(buffer: EpisodeBuffer, episodes: Episode) -> EpisodeBuffer:
    """Insert a batch of episodes (every leaf ``[B, ...]``), overwriting the oldest."""
    batch = episodes.reward.shape[0]
    idx = (buffer.insert_pos + jnp.arange(batch)) % buffer.capacity
    data = jax.tree.map(lambda store, new: store.at[idx].set(new), buffer.data, episodes)
    return buffer.replace(
        data=data,
        insert_pos=(buffer.insert_pos + batch) % buffer.capacity,
        size=jnp.minimum(buffer.size + batch, buffer.capacity),
    )


def buffer_sample(buffer: EpisodeBuffer, key: Array, batch_size: int) -> Episode:
    """``batch_size`` distinct episodes drawn uniformly from the filled slots (without
    replacement, as PyMARL's ``ReplayBuffer.sample``: ``np.random.choice(episodes_in_buffer,
    batch_size, replace=False)``, ``src/components/episode_buffer.py`` line 240).

    Every filled slot gets a uniform score and the ``batch_size`` highest are taken, which is a
    uniformly random subset. While fewer than ``batch_size`` slots are filled the batch repeats
    filled slots (the loop does not learn from it then).
    """
    scores = jax.random.uniform(key, (buffer.capacity,))
    filled = jnp.arange(buffer.capacity) < buffer.size
    _, idx = jax.lax.top_k(jnp.where(filled, scores, -1.0), batch_size)
    idx = jnp.where(filled[idx], idx, idx % jnp.maximum(buffer.size, 1))
    return jax.tree.map(lambda x: x[idx], buffer.data)


def time_outs_terminal(episodes: Episode) -> Episode:
    """Episodes whose last real step is terminal whether it ended the episode or its time
    limit did: SMAC with ``continuing_episode=False`` (its default) reports a time-out as
    ``terminated`` without ``info["episode_limit"]`` (``smac/env/starcraft2/starcraft2.py``
    lines 528-531), and PyMARL's episode runner then stores ``terminated = True``
    (``src/runners/episode_runner.py`` line 75), so its targets do not bootstrap there."""
    mask = episodes.mask
    later = jnp.concatenate([mask[..., 1:], jnp.zeros_like(mask[..., :1])], axis=-1)
    return episodes.replace(terminated=episodes.terminated | (mask & ~later))


def cut_episodes(episodes: Episode, length: int) -> Episode:
    """A batch of episodes (leaves ``[B, T(+1), ...]``) cut to its first ``length`` steps:
    ``[B, length(+1), ...]``. Exact for every loss when no episode is longer than ``length``
    (the steps cut off are padding)."""
    steps = slice(None, length)
    with_next = slice(None, length + 1)  # obs, state and avail keep the state after the last step
    return episodes.replace(
        obs=episodes.obs[:, with_next],
        state=episodes.state[:, with_next],
        avail=episodes.avail[:, with_next],
        actions=episodes.actions[:, steps],
        action_inputs=episodes.action_inputs[:, steps],
        reward=episodes.reward[:, steps],
        terminated=episodes.terminated[:, steps],
        mask=episodes.mask[:, steps],
    )
