"""Pieces every learner uses on a replayed batch: inputs, initialisation, optimisers.

The masked losses they average with are :mod:`ignt_jax.nn.losses`'.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

from ignt_jax.algos.episode import Episode
from ignt_jax.config import Config
from ignt_jax.nn.networks import agent_inputs
from ignt_jax.nn.torch_init import torch_reinit

Array = jax.Array


def episode_inputs(ep: Episode) -> Array:
    """Agent inputs for every step of time-major episodes: ``[T+1, B, N, O + A + N]``.

    Step ``t`` sees ``obs[t]`` and the action taken at ``t - 1`` (zeros at ``t = 0``).
    """
    last = jnp.concatenate([jnp.zeros_like(ep.action_inputs[:1]), ep.action_inputs], axis=0)
    return agent_inputs(ep.obs, last)


def zero_hidden(n_agents: int, hidden_dim: int):
    """``init_hidden(batch) -> [batch, N, H]`` zeros: every learner's fresh recurrent state."""

    def init_hidden(batch: int) -> Array:
        return jnp.zeros((batch, n_agents, hidden_dim))

    return init_hidden


def initialise_as(config: Config, params, key: Array):
    """``params`` redrawn as PyTorch initialises them (``config.init == "torch"``, the
    reference implementations' start; IGNT's transform keeps its own) or as flax drew them."""
    return torch_reinit(params, key) if config.init == "torch" else params


def make_optimizer(config: Config, lr: float) -> optax.GradientTransformation:
    """PyMARL's optimiser: global-norm clipping, then RMSprop (alpha 0.99, eps 1e-5) or Adam.

    RMSprop as PyTorch's ``torch.optim.RMSprop`` (PyMARL ``src/learners/q_learner.py`` line 30,
    the FOP release's ``src/learners/fop_learner.py`` lines 40-42): ``g / (sqrt(v) + eps)``, eps outside the
    root, where optax's default is ``g / sqrt(v + eps)`` (29x smaller first steps at |g| 1e-3).
    """
    if config.optimizer == "rmsprop":
        opt = optax.rmsprop(lr, decay=config.rms_alpha, eps=config.rms_eps, eps_in_sqrt=False)
    else:
        opt = optax.adam(lr)
    return optax.chain(optax.clip_by_global_norm(config.grad_clip), opt)


def gradient_step(learner, loss_fn, optimizer: optax.GradientTransformation):
    """One optimiser step on ``loss_fn(params) -> (loss, metrics)``: ``-> (learner, metrics)``."""
    grads, metrics = jax.grad(loss_fn, has_aux=True)(learner.params)
    updates, opt_state = optimizer.update(grads, learner.opt_state, learner.params)
    params = optax.apply_updates(learner.params, updates)
    return learner.replace(params=params, opt_state=opt_state), metrics


def gather_actions(q: Array, actions: Array) -> Array:
    """``q [..., A]`` at integer ``actions [...]`` -> ``[...]``."""
    return jnp.take_along_axis(q, actions[..., None], axis=-1)[..., 0]
