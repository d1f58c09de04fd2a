"""What the soft actor-critics (FOP and IGNT-MAC) share: the temperature α and its target.

α weighs the entropy in both the critic target (Eq. 12) and the actor objective (Eqs. 15-16);
FOP anneals it linearly, or it is tuned towards a target entropy (``alpha_mode: auto``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.core import Env
from ignt_jax.config import Config
from ignt_jax.nn.schedules import linear_schedule

Array = jax.Array


def temperature(config: Config, params: dict, t_env: Array) -> Array:
    """α: FOP's annealing (0.5 -> 0.05 by default) or ``exp(log_alpha)`` when tuned."""
    if config.alpha_mode == "auto":
        return jnp.exp(params["log_alpha"])
    return linear_schedule(
        config.alpha_start, config.alpha_finish, config.alpha_anneal_steps, t_env
    )


def target_entropy(config: Config, env: Env) -> float:
    """Per-agent target entropy for automatic tuning."""
    if env.discrete:
        return config.target_entropy_scale * float(jnp.log(env.n_actions))
    return -float(env.action_dim)
