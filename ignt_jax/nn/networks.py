"""Shared networks: the recurrent agent (PyMARL's RNNAgent), policy heads and utilities.

Every agent shares one set of parameters; the input is ``obs ‖ last action ‖ agent id``
(:func:`agent_inputs`). Modules broadcast over any leading axes, so ``[B, N, in]`` inputs give
``[B, N, out]`` outputs with the agent axis kept.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from ignt_jax.nn.recurrence import gru_sequence

Array = jax.Array


class RecurrentAgent(nn.Module):
    """Dense -> ReLU -> GRU -> Dense, one step: ``(h [..., H], x [..., in]) -> (h', out)``.

    The module defines the parameters (``init``) and the reference semantics; acting and
    learning both run the agent through :func:`unroll` (:func:`agent_step` is its one-step
    form), one forward pass reading this module's parameters (``tests/test_networks.py``
    checks it against ``apply``).
    """

    hidden_dim: int
    out_dim: int

    @nn.compact
    def __call__(self, h: Array, x: Array) -> tuple[Array, Array]:
        z = nn.relu(nn.Dense(self.hidden_dim, name="embed")(x))
        h, z = nn.GRUCell(self.hidden_dim, name="gru")(h, z)
        return h, nn.Dense(self.out_dim, name="head")(z)


class PolicyHead(nn.Module):
    """Dense -> ReLU -> Dense on recurrent features: ``[..., F] -> [..., out]`` (the actors'
    head when they share the critic's recurrent torso)."""

    hidden_dim: int
    out_dim: int

    @nn.compact
    def __call__(self, features: Array) -> Array:
        z = nn.relu(nn.Dense(self.hidden_dim, name="embed")(features))
        return nn.Dense(self.out_dim, name="head")(z)


class ConcatDense(nn.Module):
    """``Dense(features ‖ action)`` computed as ``features @ K_f + action @ K_a + b``.

    The parameters and their initialisation are ``nn.Dense``'s on the concatenation, but the
    inputs only need to broadcast against each other: features shared by many actions (every
    alternative of the actor's expectation) are multiplied once, not once per action.
    """

    features: int

    @nn.compact
    def __call__(self, x: Array, y: Array) -> Array:
        kernel = self.param(
            "kernel", nn.initializers.lecun_normal(), (x.shape[-1] + y.shape[-1], self.features)
        )
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,))
        return x @ kernel[: x.shape[-1]] + y @ kernel[x.shape[-1] :] + bias


class Utility(nn.Module):
    """An individual utility evaluated at a (transformed) action: ``Q_i(τ_i, ũ_i)``.

    ``features [..., F]`` (the critic GRU's output for agent i) and ``action [..., d]`` ->
    ``[...]``, the two broadcasting against each other. Discrete actions enter as
    (transformed) one-hot vectors (docs/design.md §6.4).
    """

    hidden_dim: int

    @nn.compact
    def __call__(self, features: Array, action: Array) -> Array:
        x = nn.relu(ConcatDense(self.hidden_dim, name="hidden")(features, action))
        return nn.Dense(1, name="out")(x)[..., 0]


def agent_inputs(obs: Array, last_action: Array) -> Array:
    """``obs [..., N, O]``, ``last_action [..., N, A]`` (one-hot or continuous) -> inputs with
    a one-hot agent id appended: ``[..., N, O + A + N]``."""
    n_agents = obs.shape[-2]
    ids = jnp.broadcast_to(
        jnp.eye(n_agents, dtype=obs.dtype), (*obs.shape[:-2], n_agents, n_agents)
    )
    return jnp.concatenate([obs, last_action.astype(obs.dtype), ids], axis=-1)


def unroll(module: RecurrentAgent, params, inputs: Array, h0: Array) -> tuple[Array, Array]:
    """Run a recurrent agent over time: ``inputs [T, ..., in]``, ``h0 [..., H]`` ->
    ``(outputs [T, ..., out], hiddens [T, ..., H])`` where ``hiddens[t]`` is the state after
    step ``t``.

    The same numbers as ``lax.scan`` over ``module.apply``, computed with the embedding, the
    GRU's input projections and the head outside the loop and a hand-written BPTT
    (:func:`ignt_jax.nn.recurrence.gru_sequence`): the unroll's gradient is most of an update.
    """
    p = params["params"]
    gru = p["gru"]
    steps, lead = inputs.shape[0], inputs.shape[1:-1]
    x = inputs.reshape(-1, inputs.shape[-1])  # [T*M, in]

    def dense(x, layer):
        return x @ layer["kernel"] + layer["bias"]

    embedded = nn.relu(dense(x, p["embed"]))
    gate_inputs = [
        dense(embedded, gru[name]).reshape(steps, -1, module.hidden_dim)
        for name in ("ir", "iz", "in")
    ]
    hiddens = gru_sequence(
        *gate_inputs,
        gru["hr"]["kernel"],
        gru["hz"]["kernel"],
        gru["hn"]["kernel"],
        gru["hn"]["bias"],
        h0.reshape(-1, module.hidden_dim),
    )  # [T, M, H]
    outputs = dense(hiddens.reshape(-1, module.hidden_dim), p["head"])
    return (
        outputs.reshape(steps, *lead, module.out_dim),
        hiddens.reshape(steps, *lead, module.hidden_dim),
    )


def agent_step(module: RecurrentAgent, params, h: Array, x: Array) -> tuple[Array, Array]:
    """One acting step, ``(h [..., H], x [..., in]) -> (h', out [..., out])``: :func:`unroll`
    over a single step, so that acting and learning share one forward pass (the numbers are
    ``module.apply(params, h, x)``'s)."""
    outputs, hiddens = unroll(module, params, x[None], h)
    return hiddens[0], outputs[0]


def masked_logits(logits: Array, avail: Array) -> Array:
    """Unavailable actions get a very negative logit (not -inf, so gradients stay finite)."""
    return jnp.where(avail, logits, -1e10)


def categorical_log_probs(logits: Array, avail: Array) -> Array:
    """Log-probabilities of a categorical policy restricted to the available actions."""
    return jax.nn.log_softmax(masked_logits(logits, avail), axis=-1)


def categorical_entropy(log_p: Array, avail: Array) -> Array:
    """Entropy ``[...]`` of a categorical policy from its log-probabilities ``[..., A]`` (as
    :func:`categorical_log_probs` gives them), summed over the available actions only."""
    return -jnp.sum(jnp.where(avail, jnp.exp(log_p) * log_p, 0.0), axis=-1)


def tanh_gaussian_sample(key: Array, mean: Array, log_std: Array) -> tuple[Array, Array]:
    """Reparameterised sample of a tanh-squashed Gaussian.

    Returns ``(pre_squash u [..., d], log π(tanh u) [...])``: the critic sees the pre-squash
    sample (docs/design.md §6.4) and the density includes the tanh correction.
    """
    std = jnp.exp(log_std)
    u = mean + std * jax.random.normal(key, mean.shape)
    return u, tanh_gaussian_log_prob(u, mean, log_std)


def tanh_gaussian_log_prob(u: Array, mean: Array, log_std: Array) -> Array:
    """``log π(tanh u)`` for pre-squash ``u``: Normal log-density minus ``Σ log(1 - tanh²u)``."""
    z = (u - mean) / jnp.exp(log_std)
    normal = -0.5 * z**2 - log_std - 0.5 * jnp.log(2.0 * jnp.pi)
    # log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), stable for large |u|.
    correction = 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))
    return jnp.sum(normal - correction, axis=-1)


def split_gaussian_head(out: Array, min_log_std: float = -5.0, max_log_std: float = 2.0):
    """``[..., 2d] -> (mean [..., d], log_std [..., d])`` with the log-std clipped."""
    mean, log_std = jnp.split(out, 2, axis=-1)
    return mean, jnp.clip(log_std, min_log_std, max_log_std)
