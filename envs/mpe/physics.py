"""MPE world physics: action forces, soft contact forces and semi-implicit Euler integration.

Follows MPE2 1.1 (``mpe2/_mpe_utils/core.py``) operation for operation, so that float32 runs
agree with MPE2's float64 ones to ~1e-6 and float64 runs (``JAX_ENABLE_X64``) to ~1e-12:

1. the force on each agent starts as its action force ``u`` (already scaled by its accel);
2. contact forces are added pair by pair, for every entity in increasing order of the other
   entity's index (MPE2's ``for a: for b > a`` loop gives exactly this order per entity);
   the force between a and b is ``contact_force * (p_a - p_b) / dist * softplus(-(dist -
   (r_a + r_b)) / margin) * margin``, applied only to movable entities and only when both
   entities collide;
3. integration: ``p += v * dt`` (with the *old* velocity), ``v *= 1 - damping``,
   ``v += f / m * dt``, then the speed is clipped to ``max_speed``.

Entities are agents first, then landmarks (MPE2's ``world.entities``). All arrays carry the
entity axis ``E`` first; the functions are pure and vmap over a batch of worlds.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

DT = 0.1
DAMPING = 0.25
CONTACT_FORCE = 1e2
CONTACT_MARGIN = 1e-3
DEFAULT_ACCEL = 5.0  # MPE2's "sensitivity" when an agent has no accel of its own
DIM_P = 2


@dataclass(frozen=True, eq=False)
class WorldSpec:
    """Static description of a world: one entry per entity (agents first, then landmarks).

    ``size, mass, max_speed``: ``[E]`` float (``max_speed = inf`` means no limit);
    ``movable, collide``: ``[E]`` bool; ``accel``: ``[A]`` float; ``silent``: ``[A]`` bool.
    """

    num_agents: int
    dim_c: int
    size: np.ndarray
    mass: np.ndarray
    max_speed: np.ndarray
    movable: np.ndarray
    collide: np.ndarray
    accel: np.ndarray
    silent: np.ndarray

    @property
    def num_entities(self) -> int:
        return int(self.size.shape[0])

    @property
    def agent_movable(self) -> np.ndarray:
        return self.movable[: self.num_agents]

    @property
    def colliders(self) -> np.ndarray:
        """Indices of the entities that collide, in entity order."""
        return np.flatnonzero(self.collide)


def make_world_spec(
    *,
    agent_size=0.05,
    landmark_size=0.05,
    agent_accel=None,
    agent_max_speed=None,
    agent_movable=True,
    agent_silent=True,
    agent_collide=True,
    landmark_collide=True,
    num_agents: int,
    num_landmarks: int,
    dim_c: int,
) -> WorldSpec:
    """Build a :class:`WorldSpec` from per-agent / per-landmark values (scalars broadcast).

    ``None`` for ``agent_accel`` means MPE2's default sensitivity 5 and for ``agent_max_speed``
    no speed limit. Landmarks never move (every MPE2 scenario here has static landmarks).
    """

    def per(value, n, default):
        arr = np.array(
            [
                default if v is None else v
                for v in np.broadcast_to(np.array(value, dtype=object), (n,))
            ],
            dtype=np.float64,
        )
        return arr

    a, m = num_agents, num_landmarks
    size = np.concatenate([per(agent_size, a, 0.05), per(landmark_size, m, 0.05)])
    max_speed = np.concatenate([per(agent_max_speed, a, np.inf), np.full(m, np.inf)])
    movable = np.concatenate([np.broadcast_to(agent_movable, (a,)), np.zeros(m, bool)])
    collide = np.concatenate(
        [np.broadcast_to(agent_collide, (a,)), np.broadcast_to(landmark_collide, (m,))]
    )
    return WorldSpec(
        num_agents=a,
        dim_c=dim_c,
        size=size,
        mass=np.ones(a + m),
        max_speed=max_speed,
        movable=movable.astype(bool),
        collide=collide.astype(bool),
        accel=per(agent_accel, a, DEFAULT_ACCEL),
        silent=np.broadcast_to(agent_silent, (a,)).astype(bool).copy(),
    )


def contact_forces(spec: WorldSpec, p_pos: jax.Array, force: jax.Array) -> jax.Array:
    """Add the pairwise soft contact forces to ``force`` (both ``[E, 2]``), in MPE2's order.

    Only colliding entities take part (a static index set), so worlds without collisions cost
    nothing. The pair matrix is vectorised; the per-entity sum runs over the other entity in
    increasing index order, as MPE2 accumulates it.
    """
    idx = spec.colliders
    if idx.size < 2:
        return force
    pos = p_pos[idx]  # [C, 2]
    delta = pos[:, None, :] - pos[None, :, :]  # [C, C, 2]: p_i - p_j
    dist = jnp.sqrt(jnp.sum(jnp.square(delta), axis=-1))  # [C, C]
    dist_min = jnp.asarray(spec.size[idx][:, None] + spec.size[idx][None, :], p_pos.dtype)
    k = CONTACT_MARGIN
    penetration = jnp.logaddexp(0.0, -(dist - dist_min) / k) * k
    # the diagonal has dist = 0: replace it before dividing so that no NaN appears at all
    off_diag = ~np.eye(idx.size, dtype=bool)
    safe_dist = jnp.where(off_diag, dist, 1.0)
    pair = CONTACT_FORCE * delta / safe_dist[..., None] * penetration[..., None]  # [C, C, 2]
    acc = force[idx]
    for j in range(idx.size):  # static, small: keeps MPE2's summation order exactly
        mask = off_diag[:, j][:, None]
        acc = jnp.where(mask, pair[:, j] + acc, acc)
    movable = spec.movable[idx][:, None]
    return force.at[idx].set(jnp.where(movable, acc, force[idx]))


def integrate(
    spec: WorldSpec, p_pos: jax.Array, p_vel: jax.Array, force: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """One Euler step of every movable entity: ``-> (p_pos, p_vel)``, each ``[E, 2]``."""
    movable = spec.movable[:, None]
    new_pos = p_pos + p_vel * DT
    vel = p_vel * (1 - DAMPING)
    vel = vel + (force / jnp.asarray(spec.mass[:, None], p_pos.dtype)) * DT
    limited = np.isfinite(spec.max_speed)
    if limited.any():
        speed = jnp.sqrt(jnp.square(vel[:, 0]) + jnp.square(vel[:, 1]))
        max_speed = jnp.asarray(np.where(limited, spec.max_speed, 1.0), p_pos.dtype)
        too_fast = jnp.asarray(limited) & (speed > max_speed)
        scaled = vel / jnp.where(too_fast, speed, 1.0)[:, None] * max_speed[:, None]
        vel = jnp.where(too_fast[:, None], scaled, vel)
    return jnp.where(movable, new_pos, p_pos), jnp.where(movable, vel, p_vel)


def world_step(
    spec: WorldSpec, p_pos: jax.Array, p_vel: jax.Array, u: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Advance the world by ``DT`` given the agents' action forces ``u [A, 2]``."""
    force = jnp.zeros_like(p_pos).at[: spec.num_agents].set(u.astype(p_pos.dtype))
    force = contact_forces(spec, p_pos, force)
    return integrate(spec, p_pos, p_vel, force)
