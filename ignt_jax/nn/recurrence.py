"""The GRU over a whole sequence, with a hand-written backward pass (BPTT).

Every learner unrolls its recurrent networks over replayed episodes, and on a CPU that unroll's
gradient is most of an update. Two things make it cheaper than ``lax.scan`` over
``flax.linen.GRUCell`` differentiated by autodiff, with the same numbers:

* the input-to-gate projections ``W_i x_t`` of every step are one matmul before the loop, so
  only the hidden-to-hidden products stay inside it;
* the backward loop carries only ``∂L/∂h``; the weight gradients ``Σ_t h_{t-1}ᵀ δ_t`` are one
  matmul over all steps after it (autodiff accumulates them inside the loop, a small matmul per
  step).

The gates are flax's ``GRUCell``'s (the parameters are the same pytree)::

    r = σ(x_r + h W_hr),  z = σ(x_z + h W_hz),  c = h W_hn + b_hn,
    n = tanh(x_n + r ⊙ c),  h' = (1 − z) ⊙ n + z ⊙ h

where ``x_r, x_z, x_n`` are the input projections (their biases included). The three
hidden-to-hidden matmuls stay separate: one fused ``[H, 3H]`` product was measured slower on
the CPU (slicing its result inside the loop costs more than it saves).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

Array = jax.Array


@jax.custom_vjp
def gru_sequence(
    x_r: Array,
    x_z: Array,
    x_n: Array,
    w_hr: Array,
    w_hz: Array,
    w_hn: Array,
    b_hn: Array,
    h0: Array,
) -> Array:
    """Hidden states after every step: ``x_* [T, M, H]``, ``w_h* [H, H]``, ``b_hn [H]``,
    ``h0 [M, H]`` -> ``[T, M, H]``."""
    return _forward(x_r, x_z, x_n, w_hr, w_hz, w_hn, b_hn, h0)[0]


def _forward(x_r, x_z, x_n, w_hr, w_hz, w_hn, b_hn, h0):
    def step(h, xs):
        xr_t, xz_t, xn_t = xs
        r = jax.nn.sigmoid(xr_t + h @ w_hr)
        z = jax.nn.sigmoid(xz_t + h @ w_hz)
        c = h @ w_hn + b_hn
        n = jnp.tanh(xn_t + r * c)
        h_new = (1.0 - z) * n + z * h
        return h_new, (h_new, r, z, c, n)

    _, (hs, r, z, c, n) = jax.lax.scan(step, h0, (x_r, x_z, x_n))
    h_prev = jnp.concatenate([h0[None], hs[:-1]], axis=0)
    return hs, (h_prev, r, z, c, n, w_hr, w_hz, w_hn)


def _backward(residuals, d_hs):
    h_prev, r, z, c, n, w_hr, w_hz, w_hn = residuals

    def step(d_h_next, xs):
        d_out, h, r, z, c, n = xs
        d_h = d_h_next + d_out
        d_an = d_h * (1.0 - z) * (1.0 - n * n)  # ∂L/∂(x_n + r ⊙ c)
        d_c = d_an * r
        d_ar = d_an * c * r * (1.0 - r)
        d_az = d_h * (h - n) * z * (1.0 - z)
        d_h_prev = d_h * z + d_ar @ w_hr.T + d_az @ w_hz.T + d_c @ w_hn.T
        return d_h_prev, (d_ar, d_az, d_an, d_c)

    d_h0, (d_ar, d_az, d_an, d_c) = jax.lax.scan(
        step, jnp.zeros_like(h_prev[0]), (d_hs, h_prev, r, z, c, n), reverse=True
    )
    flat = lambda x: x.reshape(-1, x.shape[-1])  # noqa: E731  [T, M, H] -> [T*M, H]
    h_flat = flat(h_prev)
    return (
        d_ar,
        d_az,
        d_an,
        h_flat.T @ flat(d_ar),
        h_flat.T @ flat(d_az),
        h_flat.T @ flat(d_c),
        jnp.sum(flat(d_c), axis=0),
        d_h0,
    )


gru_sequence.defvjp(_forward, _backward)
