"""Exploration and temperature schedules: pure functions of the (traced) env-step count."""

from __future__ import annotations

import jax.numpy as jnp


def linear_schedule(start: float, finish: float, duration: float, t: jnp.ndarray) -> jnp.ndarray:
    """``start`` at ``t = 0``, moving linearly to ``finish`` at ``t = duration``, then constant.

    PyMARL's epsilon schedule (1 -> 0.05 over 50k steps) and FOP's alpha annealing
    (0.5 -> 0.05) are both this shape.
    """
    frac = jnp.clip(jnp.asarray(t, jnp.float32) / max(float(duration), 1.0), 0.0, 1.0)
    return jnp.asarray(start + frac * (finish - start), jnp.float32)
