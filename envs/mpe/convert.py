"""Copy a live MPE2 environment's world into an :class:`~envs.mpe.env.MPEState`.

Used to step MPE2 and our env side by side from the same initial conditions (parity tests).
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
import numpy as np

from envs.mpe.env import MPEState


def _raw(env: Any) -> Any:
    """The MPE2 ``SimpleEnv`` under any pettingzoo wrapper (AEC or parallel)."""
    raw = getattr(env, "unwrapped", env)
    if not hasattr(raw, "world"):
        raise TypeError(f"expected an mpe2 environment, got {type(env).__name__}")
    return raw


def _goal_index(agent: Any, landmarks: list) -> int:
    """The goal landmark of an agent: ``goal_b`` (reference, speaker-listener) or a landmark
    ``goal_a`` (adversary, push); -1 when it has none."""
    for attr in ("_goal_b", "_goal_a"):
        goal = getattr(agent, attr, None)
        for k, lm in enumerate(landmarks):
            if goal is lm:
                return k
    return -1


def from_mpe2(env: Any) -> MPEState:
    """``env``: an mpe2 env (``parallel_env``, ``env`` or ``raw_env``) after ``reset``.

    Positions, velocities and utterances are copied in the default JAX float dtype (float64
    under ``JAX_ENABLE_X64``); ``time`` is MPE2's step counter.
    """
    raw = _raw(env)
    world = raw.world
    entities = world.agents + world.landmarks
    p_pos = np.stack([np.asarray(e.state.p_pos, np.float64) for e in entities])
    p_vel = np.stack(
        [
            np.zeros(world.dim_p) if e.state._p_vel is None else np.asarray(e.state.p_vel)
            for e in entities
        ]
    )
    c = np.stack(
        [
            np.zeros(world.dim_c) if a.state._c is None else np.asarray(a.state.c, np.float64)
            for a in world.agents
        ]
    ).reshape(len(world.agents), world.dim_c)
    goal = np.array([_goal_index(a, world.landmarks) for a in world.agents], np.int32)
    return MPEState(
        p_pos=jnp.asarray(p_pos, dtype=jnp.result_type(float)),
        p_vel=jnp.asarray(p_vel, dtype=jnp.result_type(float)),
        c=jnp.asarray(c, dtype=jnp.result_type(float)),
        goal=jnp.asarray(goal),
        time=jnp.asarray(raw.steps, jnp.int32),
    )
