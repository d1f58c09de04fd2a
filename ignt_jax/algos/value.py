"""Value-based baselines VDN, QMIX and QTRAN-base, as PyMARL defines them.

Recurrent agents with shared parameters give ``Q_i(τ_i, ·)``; actions are ε-greedy over the
available actions. Targets are double-Q (the online agents pick ``argmax`` at the next step,
the target networks evaluate it), optionally TD(λ); targets refresh by hard copies.

* VDN / QMIX: ``Q_tot = mixer(Q_i(τ_i, u_i), s)``, loss = masked MSE to the target.
* QTRAN-base: joint networks ``Q_jt(s, h, u)`` and ``V(s)`` over the agents' hidden states and
  one-hot actions; loss ``L_td + 1·L_opt + 0.1·L_nopt`` (:func:`ignt_jax.nn.losses.qtran_losses`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.core import Env
from ignt_jax.algos.base import Algorithm, LearnerState
from ignt_jax.algos.common import (
    episode_inputs,
    gather_actions,
    gradient_step,
    initialise_as,
    make_optimizer,
    zero_hidden,
)
from ignt_jax.algos.episode import Episode, time_major
from ignt_jax.algos.mixing import JointMixer, make_joint_mixer
from ignt_jax.config import Config, ConfigError
from ignt_jax.nn.losses import masked_mean, qtran_losses
from ignt_jax.nn.networks import RecurrentAgent, agent_inputs, agent_step, masked_logits, unroll
from ignt_jax.nn.schedules import LinearSchedule
from ignt_jax.nn.targets import td_lambda_targets

Array = jax.Array


def epsilon_greedy(key: Array, q: Array, avail: Array, epsilon: Array) -> Array:
    """``q [..., A]`` -> actions ``[...]``: greedy over available actions, or with probability
    ``epsilon`` uniformly random among them (PyMARL's EpsilonGreedyActionSelector)."""
    key_explore, key_random = jax.random.split(key)
    greedy = jnp.argmax(masked_logits(q, avail), axis=-1)
    random = jax.random.categorical(key_random, jnp.where(avail, 0.0, -jnp.inf), axis=-1)
    explore = jax.random.uniform(key_explore, greedy.shape) < epsilon
    return jnp.where(explore, random, greedy)


def value_loss(
    agent: RecurrentAgent,
    mixer: JointMixer,
    n_actions: int,
    params: dict,
    target_params: dict,
    ep: Episode,
    *,
    gamma: float,
    td_lambda: float,
    qtran_opt_coef: float,
    qtran_nopt_coef: float,
) -> tuple[Array, dict[str, Array]]:
    """The TD loss of VDN / QMIX / QTRAN on time-major episodes ``ep`` (leaves ``[T(+1), B, ...]``).

    The mixer's ``kind`` picks the loss (QTRAN's three terms, weighted by the two coefficients,
    or the masked MSE); ``gamma`` and ``td_lambda`` make the targets."""
    B = ep.reward.shape[1]
    n, hdim = ep.obs.shape[-2], agent.hidden_dim
    inputs = episode_inputs(ep)
    h0 = jnp.zeros((B, n, hdim))
    qs, hidden = unroll(agent, params["agent"], inputs, h0)  # [T+1, B, N, A], [T+1, B, N, H]
    target_qs, target_hidden = unroll(agent, target_params["agent"], inputs, h0)
    mask = ep.mask.astype(jnp.float32)
    chosen = gather_actions(qs[:-1], ep.actions)  # [T, B, N]
    # Double Q: the online agents choose the next actions, the targets evaluate them.
    next_actions = jnp.argmax(masked_logits(jax.lax.stop_gradient(qs[1:]), ep.avail[1:]), axis=-1)
    target_chosen = gather_actions(target_qs[1:], next_actions)
    one_hot = lambda a: jax.nn.one_hot(a, n_actions)  # noqa: E731
    mix = lambda p, q, s, h, a: mixer.apply(p, q, s, h, one_hot(a))  # noqa: E731
    q_tot, v = mix(params["mixer"], chosen, ep.state[:-1], hidden[:-1], ep.actions)
    next_q_tot, _ = mix(
        target_params["mixer"], target_chosen, ep.state[1:], target_hidden[1:], next_actions
    )
    targets = jax.lax.stop_gradient(
        td_lambda_targets(ep.reward, ep.terminated, ep.mask, next_q_tot, gamma, td_lambda)
    )
    metrics = {
        "td_error_abs": masked_mean(jnp.abs(q_tot - targets), mask),
        "q_taken": masked_mean(q_tot, mask),
    }
    if mixer.kind != "qtran":
        loss = masked_mean((q_tot - targets) ** 2, mask)
        return loss, metrics | {"loss": loss}
    greedy = jnp.argmax(masked_logits(qs[:-1], ep.avail[:-1]), axis=-1)
    q_jt_opt, _ = mix(params["mixer"], chosen, ep.state[:-1], hidden[:-1], greedy)
    parts = qtran_losses(
        q_jt=q_tot,
        v=v,
        q_jt_opt=q_jt_opt,
        sum_q_chosen=jnp.sum(chosen, axis=-1),
        sum_q_opt=jnp.sum(gather_actions(qs[:-1], greedy), axis=-1),
        td_target=targets,
        mask=mask,
        opt_coef=qtran_opt_coef,
        nopt_coef=qtran_nopt_coef,
    )
    metrics |= {
        "qtran_td": parts["td"],
        "qtran_opt": parts["opt"],
        "qtran_nopt": parts["nopt"],
        "qtran_gap": masked_mean(jnp.abs(q_tot - jnp.sum(chosen, axis=-1)), mask),
    }
    return parts["loss"], metrics | {"loss": parts["loss"]}


def loss_hyperparameters(config: Config) -> dict:
    """:func:`value_loss`' keyword arguments from ``config``."""
    return {
        "gamma": config.gamma,
        "td_lambda": config.td_lambda,
        "qtran_opt_coef": config.qtran_opt_coef,
        "qtran_nopt_coef": config.qtran_nopt_coef,
    }


def make_value(config: Config, env: Env) -> Algorithm:
    """VDN, QMIX or QTRAN with PyMARL's defaults."""
    if not env.discrete:
        raise ConfigError(
            f"config field 'algo' = {config.algo!r} is invalid for {config.env!r}: value-based "
            "methods need discrete actions (use an IGNT-MAC variant, e.g. vdn_ignt)"
        )
    n, n_actions = env.num_agents, env.n_actions
    agent = RecurrentAgent(config.hidden_dim, n_actions)
    mixer = make_joint_mixer(config, n)
    optimizer = make_optimizer(config, config.lr)
    epsilon_at = LinearSchedule(
        config.epsilon_start, config.epsilon_finish, config.epsilon_anneal_steps
    )
    hyper = loss_hyperparameters(config)

    def init(key: Array) -> LearnerState:
        key_agent, key_mixer, key_torch = jax.random.split(key, 3)
        h = jnp.zeros((1, n, config.hidden_dim))
        x = jnp.zeros((1, n, env.obs_dim + n_actions + n))
        params = {
            "agent": agent.init(key_agent, h, x),
            "mixer": mixer.init(
                key_mixer,
                jnp.zeros((1, n)),
                jnp.zeros((1, env.state_dim)),
                h,
                jnp.zeros((1, n, n_actions)),
            ),
        }
        params = initialise_as(config, params, key_torch)
        return LearnerState(params=params, target_params=params, opt_state=optimizer.init(params))

    def act(params, hidden, obs, last_action, avail, key, t_env, explore):
        hidden, q = agent_step(agent, params["agent"], hidden, agent_inputs(obs, last_action))
        epsilon = epsilon_at(t_env) if explore else 0.0
        return epsilon_greedy(key, q, avail, epsilon), hidden

    def update(learner: LearnerState, episodes: Episode, key: Array, t_env: Array):
        del key, t_env
        ep = time_major(episodes)
        loss_fn = lambda p: value_loss(  # noqa: E731
            agent, mixer, n_actions, p, learner.target_params, ep, **hyper
        )
        return gradient_step(learner, loss_fn, optimizer)

    return Algorithm(
        init=init,
        init_hidden=zero_hidden(n, config.hidden_dim),
        act=act,
        update=update,
        target_update_interval=config.target_update_interval,
    )
