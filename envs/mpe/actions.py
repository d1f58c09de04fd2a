"""MPE2's action layouts: decoding agent actions into forces ``u`` and utterances ``c``.

Discrete (per agent ``Discrete(n_i)``):
  * movable and silent: ``n_i = 5`` moves ``[no-op, -x, +x, -y, +y]``;
  * movable, speaking: ``n_i = 5 * dim_c``: ``move = a % 5``, ``word = a // 5`` (one-hot ``c``);
  * not movable, speaking: ``n_i = dim_c``, ``word = a``.

Continuous (per agent ``Box(0, 1, (d_i,))``, clipped to ``[0, 1]`` as MPE2's wrapper does):
  * movable: the first 5 entries, ``u = [a2 - a1, a4 - a3]``; entry 0 is unused ("no-op");
  * speaking: the next ``dim_c`` entries are the utterance itself.

The force is ``u * accel`` (accel 5 unless the agent has its own).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from envs.core import Box, Discrete
from envs.mpe.physics import WorldSpec

NUM_MOVES = 5


def action_spaces(spec: WorldSpec, continuous: bool) -> tuple[Discrete | Box, ...]:
    """One space per agent, sized as MPE2 sizes them."""
    spaces = []
    for i in range(spec.num_agents):
        movable, silent = bool(spec.movable[i]), bool(spec.silent[i])
        if continuous:
            dim = (NUM_MOVES if movable else 0) + (0 if silent else spec.dim_c)
            spaces.append(Box(0.0, 1.0, (dim,)))
        else:
            n = NUM_MOVES if movable else 1
            spaces.append(Discrete(n if silent else n * spec.dim_c))
    return tuple(spaces)


def _move_vector(move: jax.Array, dtype) -> jax.Array:
    """``[A] int -> [A, 2]`` unit moves: 1 -x, 2 +x, 3 -y, 4 +y."""
    x = jnp.where(move == 1, -1.0, jnp.where(move == 2, 1.0, 0.0))
    y = jnp.where(move == 3, -1.0, jnp.where(move == 4, 1.0, 0.0))
    return jnp.stack([x, y], axis=-1).astype(dtype)


def decode_discrete(spec: WorldSpec, actions: jax.Array, dtype) -> tuple[jax.Array, jax.Array]:
    """``actions [A] int -> (u [A, 2], c [A, dim_c])``."""
    movable = jnp.asarray(spec.agent_movable)
    move = jnp.where(movable, actions % NUM_MOVES, 0)
    word = jnp.where(movable, actions // NUM_MOVES, actions)
    u = _move_vector(move, dtype) * jnp.asarray(spec.accel[:, None], dtype)
    u = jnp.where(movable[:, None], u, 0.0)
    speaks = jnp.asarray(~spec.silent)[:, None]
    c = jnp.where(speaks, jax.nn.one_hot(word, max(spec.dim_c, 1), dtype=dtype), 0.0)
    return u, c[:, : spec.dim_c]


def decode_continuous(spec: WorldSpec, actions: jax.Array, dtype) -> tuple[jax.Array, jax.Array]:
    """``actions [A, action_dim] float -> (u [A, 2], c [A, dim_c])``; padding is ignored."""
    a = jnp.clip(actions, 0.0, 1.0)
    movable = spec.agent_movable
    u = jnp.stack([a[:, 2] - a[:, 1], a[:, 4] - a[:, 3]], axis=-1) if a.shape[1] >= 5 else None
    if u is None:
        u = jnp.zeros((spec.num_agents, 2), dtype)
    u = u.astype(dtype) * jnp.asarray(spec.accel[:, None], dtype)
    u = jnp.where(jnp.asarray(movable)[:, None], u, 0.0)
    # the utterance starts after the 5 move entries for movable agents, at 0 otherwise
    start = np.where(movable, NUM_MOVES, 0)
    cols = start[:, None] + np.arange(spec.dim_c)[None, :]  # [A, dim_c], static
    cols = np.minimum(cols, a.shape[1] - 1)
    c = jnp.take_along_axis(a, jnp.asarray(cols), axis=1).astype(dtype)
    c = jnp.where(jnp.asarray(~spec.silent)[:, None], c, 0.0)
    return u, c
