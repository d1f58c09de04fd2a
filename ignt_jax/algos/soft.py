"""What the soft actor-critics (FOP and IGNT-MAC) share: the temperature α and its target.

α weighs the entropy in both the critic target (Eq. 12) and the actor objective (Eqs. 15-16);
FOP anneals it linearly, or it is tuned towards a target entropy (``alpha_mode: auto``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from envs.core import Env
from ignt_jax.config import Config
from ignt_jax.nn.schedules import LinearSchedule

Array = jax.Array


class Temperature(NamedTuple):
    """How α is set: tuned (``alpha_mode: auto``, ``α = exp(log_alpha)`` trained towards the
    target entropy) or annealed (``α = anneal(t_env)``, FOP's 0.5 -> 0.05 by default)."""

    tuned: bool
    anneal: LinearSchedule

    @classmethod
    def of(cls, config: Config) -> Temperature:
        """The config's temperature (read once, where an algorithm is built)."""
        return cls(
            tuned=config.alpha_mode == "auto",
            anneal=LinearSchedule(
                config.alpha_start, config.alpha_finish, config.alpha_anneal_steps
            ),
        )


def temperature(schedule: Temperature, log_alpha: Array, t_env: Array) -> Array:
    """α at ``t_env``: ``exp(log_alpha)`` when tuned, else the annealing schedule's value."""
    if schedule.tuned:
        return jnp.exp(log_alpha)
    return schedule.anneal(t_env)


def target_entropy(config: Config, env: Env) -> float:
    """Per-agent target entropy for automatic tuning."""
    if env.discrete:
        return config.target_entropy_scale * float(jnp.log(env.n_actions))
    return -float(env.action_dim)


def soft_hyperparameters(config: Config, env: Env) -> dict:
    """The loss arguments both soft actor-critics take, from ``config`` (and the env's action
    space, for the target entropy): ``gamma``, ``td_lambda``, ``alpha_schedule``,
    ``ent_target``."""
    return {
        "gamma": config.gamma,
        "td_lambda": config.td_lambda,
        "alpha_schedule": Temperature.of(config),
        "ent_target": target_entropy(config, env),
    }
