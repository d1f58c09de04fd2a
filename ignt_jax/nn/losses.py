"""Masked losses on padded episode batches: the masked mean, twin critics' TD loss, QTRAN's.

Every loss takes arrays and its coefficients as arguments (no configuration object), so that a
caller may pass them as traced values; padding steps are masked out (PyMARL's averages).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

Array = jax.Array


def masked_mean(x: Array, mask: Array) -> Array:
    """``Σ mask·x / Σ mask`` over the entries of ``x`` (PyMARL's masked average), ``mask``
    broadcast to ``x``'s shape first (``mask [T, B, 1]`` with ``x [T, B, N]`` averages over
    all ``N`` entries of each real step); an all-padded batch gives 0, not NaN."""
    x = jnp.asarray(x)
    mask = jnp.broadcast_to(jnp.asarray(mask, x.dtype), x.shape)
    return jnp.sum(x * mask) / jnp.maximum(jnp.sum(mask), 1.0)


def critics_td_loss(q: Array, targets: Array, mask: Array) -> Array:
    """Twin critics fitted to one target: ``Σ_c masked MSE(q[c], targets)`` for ``q [C, ...]``."""
    return jnp.sum(jax.vmap(lambda q_c: masked_mean((q_c - targets) ** 2, mask))(q))


def qtran_losses(
    q_jt: Array,
    v: Array,
    q_jt_opt: Array,
    sum_q_chosen: Array,
    sum_q_opt: Array,
    td_target: Array,
    mask: Array,
    opt_coef: float = 1.0,
    nopt_coef: float = 0.1,
) -> dict[str, Array]:
    """QTRAN-base's loss ``L = L_td + opt_coef·L_opt + nopt_coef·L_nopt`` (PyMARL's learner).

    Inputs are ``[...]`` (e.g. ``[T, B]``), ``mask`` in {0, 1} marks real steps:
      * ``q_jt = Q_jt(s, u)`` at the taken action, ``v = V_jt(s)``;
      * ``q_jt_opt = Q_jt(s, ū)`` at the individually greedy action ``ū`` (the current
        network, not the target, as in PyMARL);
      * ``sum_q_chosen = Σ_i Q_i(τ_i, u_i)``, ``sum_q_opt = Σ_i max_a Q_i(τ_i, a)``;
      * ``td_target`` = ``r + γ(1 - term) Q_jt⁻(s', ū')`` (or a λ-return).

    ``L_td = mean_m (q_jt - sg(td_target))²``;
    ``L_opt = mean_m (sum_q_opt - sg(q_jt_opt) + v)²``;
    ``L_nopt = mean_m min(sum_q_chosen - sg(q_jt) + v, 0)²``.
    Stop-gradients ``sg`` exactly where PyMARL ``.detach()``es: the target, and ``Q_jt`` inside
    the opt / nopt terms, so those two train the individual ``Q_i`` and ``V`` only, and ``Q_jt``
    is trained by ``L_td`` alone. ``mean_m`` is ``Σ mask·x / Σ mask``.
    """
    sg = jax.lax.stop_gradient
    td = masked_mean((q_jt - sg(td_target)) ** 2, mask)
    opt = masked_mean((sum_q_opt - sg(q_jt_opt) + v) ** 2, mask)
    nopt = masked_mean(jnp.minimum(sum_q_chosen - sg(q_jt) + v, 0.0) ** 2, mask)
    return {"loss": td + opt_coef * opt + nopt_coef * nopt, "td": td, "opt": opt, "nopt": nopt}
