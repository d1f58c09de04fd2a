"""Scripted opponents for the cooperative views (our own design, not MPE2's).

Each policy maps the current world to a desired direction; :func:`direction_to_action` turns a
direction into an action in the env's layout (discrete: the move most aligned with it, no-op
for a zero direction; continuous: the direction's positive/negative parts on the four move
entries). All functions are pure and jittable.

* ``flee`` (prey): run straight away from the nearest predator. Beyond ``|x| = ARENA_SOFT``
  the outward part of that direction fades out (judged where the
  prey would coast to, ``p + COAST * v``) (gone at ``ARENA_EDGE``, where MPE2's
  out-of-arena penalty starts), so the prey slides along the wall, and a push of up to
  ``WALL_PUSH`` toward the centre is added: it stays inside.
* ``nearest_landmark`` (Physical Deception's adversary): go to the landmark nearest to the good
  agents' centroid (the landmark they crowd around is the likely goal), braking with
  ``BRAKE * velocity`` so that bang-bang moves do not overshoot; stop within ``ARRIVED``.
* ``random``: a uniformly random action (discrete over the 5 moves, continuous uniform [0, 1]).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

ARENA_SOFT = 0.7
ARENA_EDGE = 0.9
ARRIVED = 0.05
WALL_PUSH = 0.5
COAST = 0.4  # how far a moving agent coasts per unit speed: dt / damping
BRAKE = 0.3
# the unit move of discrete actions 1..4: -x, +x, -y, +y
# numpy, not jnp: importing a module must not start JAX's backend (jax.distributed needs that)
MOVES = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]], np.float32)


def direction_to_action(direction: jax.Array, continuous: bool) -> jax.Array:
    """``direction [2] ->`` a discrete move ``[]`` int32, or ``[5]`` floats in ``[0, 1]``."""
    norm = jnp.sqrt(jnp.sum(jnp.square(direction)))
    unit = direction / jnp.where(norm > 0, norm, 1.0)
    if continuous:
        x, y = unit[0], unit[1]
        return jnp.stack(
            [0.0, jnp.maximum(-x, 0), jnp.maximum(x, 0), jnp.maximum(-y, 0), jnp.maximum(y, 0)]
        ).astype(jnp.float32)
    move = 1 + jnp.argmax(jnp.asarray(MOVES, unit.dtype) @ unit)
    return jnp.where(norm > 0, move, 0).astype(jnp.int32)


def flee_direction(prey: jax.Array, prey_vel: jax.Array, predators: jax.Array) -> jax.Array:
    """``prey [2], prey_vel [2], predators [P, 2] -> [2]``: away from the nearest predator,
    kept in the arena (the wall terms look at where the prey coasts to, ``p + COAST * v``)."""
    d = jnp.sqrt(jnp.sum(jnp.square(predators - prey), axis=-1))
    away = prey - predators[jnp.argmin(d)]
    away = away / jnp.maximum(jnp.sqrt(jnp.sum(jnp.square(away))), 1e-6)
    ahead = prey + COAST * prey_vel
    depth = jnp.clip((jnp.abs(ahead) - ARENA_SOFT) / (ARENA_EDGE - ARENA_SOFT), 0.0, 1.0)
    outward = jnp.sign(away) == jnp.sign(ahead)
    along_wall = away * jnp.where(outward, 1.0 - depth, 1.0)
    return along_wall - WALL_PUSH * depth * jnp.sign(ahead)


def nearest_landmark_direction(
    agent: jax.Array, agent_vel: jax.Array, good: jax.Array, landmarks: jax.Array
) -> jax.Array:
    """``agent [2], agent_vel [2], good [G, 2], landmarks [L, 2] -> [2]``: toward the landmark
    nearest to the good agents' centroid, braking (``- BRAKE * vel``) so as not to overshoot;
    zero once within ``ARRIVED``."""
    centroid = jnp.mean(good, axis=0)
    k = jnp.argmin(jnp.sum(jnp.square(landmarks - centroid), axis=-1))
    to_target = landmarks[k] - agent
    arrived = jnp.sqrt(jnp.sum(jnp.square(to_target))) < ARRIVED
    return jnp.where(arrived, 0.0, to_target - BRAKE * agent_vel)


def random_action(key: jax.Array, continuous: bool) -> jax.Array:
    """A uniformly random action of a movable, silent agent."""
    if continuous:
        return jax.random.uniform(key, (5,), jnp.float32)
    return jax.random.randint(key, (), 0, 5, jnp.int32)
