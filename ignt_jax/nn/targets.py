"""TD(λ) targets over padded, time-major episode batches (docs/design.md §6.1).

Every array is time-major, ``[T, ...]`` (any trailing batch dims). ``next_values[t]`` is the
(target) value of the state reached *after* step ``t``, ``V(s_{t+1})``: a soft value, a
``Q_jt⁻(τ', ũ') - α Σ log π`` (Eq. 12) or a max-Q, whatever the algorithm bootstraps from.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

Array = jax.Array


def td_lambda_targets(
    rewards: Array,
    terminated: Array,
    mask: Array,
    next_values: Array,
    gamma: float | Array,
    lam: float | Array,
) -> Array:
    """λ-returns ``G [T, ...]`` by a reverse ``lax.scan``::

        G_t     = r_t + γ (1 - term_t) [(1 - λ) V_{t+1} + λ (mask_{t+1} ? G_{t+1} : V_{t+1})]
        G_{T-1} = r_{T-1} + γ (1 - term_{T-1}) V_T

    ``terminated`` (a true end) bootstraps with 0; a truncated episode (its mask ends while
    ``terminated`` is 0) bootstraps from ``V`` at its last step; nothing crosses an episode end,
    since the recursion only continues into step ``t + 1`` where ``mask_{t+1}`` is 1. ``λ = 0``
    is the one-step target, ``λ = 1`` the Monte-Carlo return (with bootstrap at truncation).
    Padded steps (mask 0) get finite values of the same formula; losses mask them out.

    Args:
      rewards, terminated, mask, next_values: ``[T, ...]`` (``terminated``/``mask`` bool or
        {0, 1} floats).
      gamma, lam: scalars (floats or traced arrays, so that a sweep may vmap them).
    """
    rewards = jnp.asarray(rewards)
    dtype = jnp.result_type(rewards.dtype, jnp.float32)
    rewards = rewards.astype(dtype)
    cont = 1.0 - jnp.asarray(terminated).astype(dtype)
    valid = jnp.asarray(mask).astype(dtype)
    values = jnp.asarray(next_values).astype(dtype)
    gamma = jnp.asarray(gamma, dtype)
    lam = jnp.asarray(lam, dtype)
    shapes = {rewards.shape, cont.shape, valid.shape, values.shape}
    if len(shapes) != 1:
        raise ValueError(f"td_lambda_targets: inputs must share one shape [T, ...], got {shapes}")

    # mask_{t+1} and the λ-mixing input of step t; the last step has no successor (mask 0).
    valid_next = jnp.concatenate([valid[1:], jnp.zeros_like(valid[:1])], axis=0)

    def step(g_next, xs):
        r, c, v, m_next = xs
        tail = m_next * g_next + (1.0 - m_next) * v  # mask_{t+1} ? G_{t+1} : V_{t+1}
        g = r + gamma * c * ((1.0 - lam) * v + lam * tail)
        return g, g

    _, returns = jax.lax.scan(
        step, jnp.zeros_like(values[0]), (rewards, cont, values, valid_next), reverse=True
    )
    return returns


def one_step_targets(
    rewards: Array, terminated: Array, next_values: Array, gamma: float | Array
) -> Array:
    """``y_t = r_t + γ (1 - term_t) V_{t+1}``: the ``λ = 0`` case, any shape."""
    cont = 1.0 - jnp.asarray(terminated).astype(jnp.float32)
    return jnp.asarray(rewards, jnp.float32) + gamma * cont * jnp.asarray(next_values, jnp.float32)
