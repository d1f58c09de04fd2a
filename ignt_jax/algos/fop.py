"""FOP (Zhang et al., 2021): factorised soft actor-critic with the IGO-respecting mixer.

Individual soft critics ``Q_i(τ_i, ·)`` (recurrent, shared parameters; ``config.n_critics``
copies, two by default, the min is used), soft values ``V_i = α logsumexp(Q_i / α)`` over
available actions, and FOP's mixer ``Q_tot = Σ λ_i(s, u)(Q_i − V_i) + Σ V_i (+ V(s))``
(:class:`ignt_jax.mixers.FOPMixer`).
Critic target: ``y = r + γ(1 − terminated)[min_c Q_tot,c⁻(s', u') − α Σ_i log π_i(u'_i)]``,
``u' ~ π``, optionally TD(λ). Actors: discrete soft actor-critic against the individual
critics, ``Σ_a π_i(a)(α log π_i(a) − min_c Q_i,c(a))``. α is annealed 0.5 → 0.05 (or tuned).
Everything the actors share with IGNT-MAC (sampling, modes, temperature, optimisers) is
imported from :mod:`ignt_jax.algos.mac`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.core import Env
from ignt_jax.algos.base import Algorithm, LearnerState
from ignt_jax.algos.common import (
    critics_td_loss,
    episode_inputs,
    gather_actions,
    gradient_step,
    initialise_as,
    masked_mean,
    zero_hidden,
)
from ignt_jax.algos.mac import (
    MACNets,
    make_actor_act,
    make_nets,
    make_optimizer_tree,
    policy_sample,
    target_entropy,
    temperature,
)
from ignt_jax.buffer import Episode, time_major
from ignt_jax.config import Config
from ignt_jax.mixers import soft_value
from ignt_jax.networks import RecurrentAgent, categorical_log_probs, unroll
from ignt_jax.targets import td_lambda_targets

Array = jax.Array


def critic_values(critic_net: RecurrentAgent, critic_params, inputs: Array, h0: Array) -> Array:
    """Every critic's ``Q_i(τ_i, ·)`` over time: ``-> [C, T+1, B, N, A]``."""
    return jax.vmap(lambda p: unroll(critic_net, p, inputs, h0)[0])(critic_params)


def fop_losses(
    nets: MACNets,
    critic_net: RecurrentAgent,
    config: Config,
    ent_target: float,
    params: dict,
    target_critic: dict,
    ep: Episode,
    key: Array,
    t_env: Array,
) -> tuple[Array, dict[str, Array]]:
    B = ep.reward.shape[1]
    n, a = nets.n_agents, nets.action_width
    alpha = jax.lax.stop_gradient(temperature(config, params, t_env))
    inputs = episode_inputs(ep)
    h0 = jnp.zeros((B, n, config.hidden_dim))
    mask = ep.mask.astype(jnp.float32)
    actor_out, _ = unroll(nets.actor, params["actor"], inputs, h0)
    qs = critic_values(critic_net, params["critic"]["q"], inputs, h0)
    target_qs = critic_values(critic_net, target_critic["q"], inputs, h0)

    def mix(mixer_params, q_all, actions, avail, state):
        chosen = gather_actions(q_all, actions)
        vs = soft_value(q_all, alpha, avail)
        q_tot, _ = nets.mixer.apply(
            mixer_params, chosen, state, None, jax.nn.one_hot(actions, a), vs
        )
        return q_tot

    mix_both = jax.vmap(mix, in_axes=(0, 0, None, None, None))
    next_actions, _, logp_next = policy_sample(
        nets, key, jax.lax.stop_gradient(actor_out[1:]), ep.avail[1:]
    )
    next_q = mix_both(
        target_critic["mixer"], target_qs[:, 1:], next_actions, ep.avail[1:], ep.state[1:]
    )
    next_v = jnp.min(next_q, axis=0) - alpha * logp_next
    targets = jax.lax.stop_gradient(
        td_lambda_targets(ep.reward, ep.terminated, ep.mask, next_v, config.gamma, config.td_lambda)
    )
    q_tot = mix_both(
        params["critic"]["mixer"], qs[:, :-1], ep.actions, ep.avail[:-1], ep.state[:-1]
    )
    critic_loss = critics_td_loss(q_tot, targets, mask)

    log_p = categorical_log_probs(actor_out[:-1], ep.avail[:-1])
    probs = jnp.exp(log_p)
    q_min = jax.lax.stop_gradient(jnp.min(qs[:, :-1], axis=0))
    per_agent = jnp.sum(jnp.where(ep.avail[:-1], probs * (alpha * log_p - q_min), 0.0), axis=-1)
    actor_loss = masked_mean(jnp.sum(per_agent, axis=-1), mask)
    entropy = -jnp.sum(jnp.where(ep.avail[:-1], probs * log_p, 0.0), axis=-1)
    alpha_loss = 0.0
    if config.alpha_mode == "auto":
        alpha_loss = -params["log_alpha"] * jax.lax.stop_gradient(
            masked_mean(ent_target - entropy, mask[..., None])
        )
    loss = critic_loss + actor_loss + alpha_loss
    return loss, {
        "loss": loss,
        "critic_loss": critic_loss,
        "actor_loss": actor_loss,
        "td_error_abs": masked_mean(jnp.abs(q_tot[0] - targets), mask),
        "q_taken": masked_mean(q_tot[0], mask),
        "entropy": masked_mean(entropy, mask[..., None]),
        "alpha": alpha,
    }


def make_fop(config: Config, env: Env) -> Algorithm:
    nets = make_nets(config, env)  # actor and FOP mixer (checks for discrete actions)
    critic_net = RecurrentAgent(config.hidden_dim, env.n_actions)
    ent_target = target_entropy(config, env)
    n, a = env.num_agents, env.n_actions

    def init(key: Array) -> LearnerState:
        key_actor, key_q, key_mixer, key_torch = jax.random.split(key, 4)
        h = jnp.zeros((1, n, config.hidden_dim))
        x = jnp.zeros((1, n, env.obs_dim + a + n))
        mixer_args = (jnp.zeros((1, n)), jnp.zeros((1, env.state_dim)), h, jnp.zeros((1, n, a)))
        params = {
            "actor": nets.actor.init(key_actor, h, x),
            "critic": {
                "q": jax.vmap(lambda k: critic_net.init(k, h, x))(
                    jax.random.split(key_q, config.n_critics)
                ),
                "mixer": jax.vmap(lambda k: nets.mixer.init(k, *mixer_args, jnp.zeros((1, n))))(
                    jax.random.split(key_mixer, config.n_critics)
                ),
            },
            "log_alpha": jnp.log(jnp.float32(config.alpha_start))
            if config.alpha_mode == "auto"
            else jnp.zeros(()),
        }
        params = initialise_as(config, params, key_torch)
        opt_state = make_optimizer_tree(config, params).init(params)
        return LearnerState(params=params, target_params=params, opt_state=opt_state)

    def update(learner: LearnerState, episodes: Episode, key: Array, t_env: Array):
        ep = time_major(episodes)
        loss_fn = lambda p: fop_losses(  # noqa: E731
            nets, critic_net, config, ent_target, p, learner.target_params["critic"], ep, key, t_env
        )
        return gradient_step(learner, loss_fn, make_optimizer_tree(config, learner.params))

    return Algorithm(
        init=init,
        init_hidden=zero_hidden(n, config.hidden_dim),
        act=make_actor_act(nets),
        update=update,
        target_update_interval=config.target_update_interval,
    )
