"""Exploration and temperature schedules: pure functions of the (traced) env-step count."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp


def linear_schedule(start: float, finish: float, duration: float, t: jnp.ndarray) -> jnp.ndarray:
    """``start`` at ``t = 0``, moving linearly to ``finish`` at ``t = duration``, then constant.

    PyMARL's epsilon schedule (1 -> 0.05 over 50k steps) and FOP's alpha annealing
    (0.5 -> 0.05) are both this shape.
    """
    frac = jnp.clip(jnp.asarray(t, jnp.float32) / max(float(duration), 1.0), 0.0, 1.0)
    return jnp.asarray(start + frac * (finish - start), jnp.float32)


class LinearSchedule(NamedTuple):
    """:func:`linear_schedule`'s constants kept together; ``schedule(t)`` evaluates it (the
    builders make one from the config, the losses take it as an argument)."""

    start: float
    finish: float
    duration: float

    def __call__(self, t: jnp.ndarray) -> jnp.ndarray:
        return linear_schedule(self.start, self.finish, self.duration, t)
