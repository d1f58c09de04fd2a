"""FOP (Zhang et al., 2021) as the FOP release trains it (github.com/liyheng/FOP, last commit).

File and line references below are the release's (``src/...``).

* Actor: the recurrent agent (PyMARL's RNN agent, inputs ``obs ‖ last action ‖ agent id``)
  with policy logits; its policy is ε-mixed over every action,
  ``π^ε = (1 − ε) softmax(logits) + ε/|A|`` (``controllers/basic_controller.py`` lines 39-48;
  ``mask_before_softmax: False``, ``config/algs/fop.yaml`` line 6), ε going 1 → 0.05 over 5e4
  steps (``fop.yaml`` lines 3-5; ``Config.epsilon_*``), in acting and in the learner.
* Critics: ``config.n_critics`` (two, as the release) feed-forward MLPs ``Dense(64) → ReLU →
  Dense(64) → ReLU → Dense(|A|)`` on ``obs ‖ agent id`` (``modules/critics/fop.py`` lines
  18-26, 28-43), each with its own FOP mixer (:class:`ignt_jax.nn.mixers.FOPMixer`,
  ``modules/mixers/fop.py``) and soft values ``V_i = α logsumexp(Q_i/α)`` over every action.
* Critic target (``learners/fop_learner.py`` lines 129-166):
  ``y_t = G^λ_t − α · mean_i log π^ε_i(u'_{t+1,i})`` with ``G^λ`` the λ-return (λ = 0.8) of
  ``min_c Q_tot,c⁻(s_{t+1}, u'_{t+1})``, ``u' ~ π^ε``: the entropy term enters once, outside
  the λ-return, undiscounted, averaged over agents.
* Actor loss (lines 63-83): ``mean_{t,b,i} Σ_a π^ε_i(a)(α log π^ε_i(a) − min_c Q_i,c(a))`` over
  every action (unavailable ones at probability 1e-10), averaged over agents.
* Order and optimisers (lines 40-42, 85-89, 98-100, 193-202): the actor is stepped first
  (RMSprop, clipped on its own); the critic target then samples from the stepped actor; each
  critic with its mixer is stepped and clipped on its own.
* Temperature ``α = max(0.05, 0.5 − t/2e5)`` (lines 54, 120): :func:`ignt_jax.algos.soft.
  temperature` with ``alpha_start 0.5, alpha_finish 0.05, alpha_anneal_steps 90000``, or tuned
  (``alpha_mode: auto``, not in the release).
* Learning starts once the replay holds ``burn_in_episodes`` episodes (100 in the release:
  ``fop.yaml`` line 25 is ``burn_in_period``, which ``ReplayBuffer.can_sample``,
  ``components/episode_buffer.py`` lines 232-233, compares with the episodes in the buffer),
  a condition of the training loop's, not of this update.
"""

from __future__ import annotations

from dataclasses import dataclass

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from envs.core import Env
from ignt_jax.algos.base import Algorithm, LearnerState
from ignt_jax.algos.common import (
    episode_inputs,
    gather_actions,
    initialise_as,
    make_optimizer,
    zero_hidden,
)
from ignt_jax.algos.episode import Episode, time_major
from ignt_jax.algos.soft import Temperature, soft_hyperparameters, temperature
from ignt_jax.config import Config, ConfigError
from ignt_jax.nn.losses import critics_td_loss, masked_mean
from ignt_jax.nn.mixers import FOPMixer, soft_value
from ignt_jax.nn.networks import RecurrentAgent, agent_inputs, agent_step, masked_logits, unroll
from ignt_jax.nn.schedules import LinearSchedule
from ignt_jax.nn.targets import td_lambda_targets

Array = jax.Array

# The release sets unavailable actions' probabilities to this constant in the learner
# (learners/fop_learner.py lines 64, 66, 132).
UNAVAILABLE_PROB = 1e-10
# log of a probability is taken at no less than this (float32's smallest normal): it only
# changes a probability that underflowed to 0 (possible with ε = 0), where the release's
# log would give -inf and its loss NaN.
_TINY = float(jnp.finfo(jnp.float32).tiny)


class FeedForwardCritic(nn.Module):
    """FOP's individual critic ``Q_i(o_i, ·)`` (``modules/critics/fop.py`` lines 18-26):
    ``Dense(H) → ReLU → Dense(H) → ReLU → Dense(A)``; ``x [..., O + N] -> [..., A]``.

    The release fixes ``H`` at 64; here it is ``config.hidden_dim`` (64 by default, the same
    width as the agent's), so that small test configs shrink it with the rest.
    """

    hidden_dim: int
    n_actions: int

    @nn.compact
    def __call__(self, x: Array) -> Array:
        x = nn.relu(nn.Dense(self.hidden_dim, name="fc1")(x))
        x = nn.relu(nn.Dense(self.hidden_dim, name="fc2")(x))
        return nn.Dense(self.n_actions, name="fc3")(x)


@dataclass(frozen=True)
class FOPNets:
    actor: RecurrentAgent
    critic: FeedForwardCritic
    mixer: FOPMixer
    n_agents: int
    n_actions: int
    soft_values_over_available: bool = False  # V_i over available actions, not all (the release)


def make_fop_nets(config: Config, env: Env) -> FOPNets:
    if not env.discrete:
        raise ConfigError(
            f"config field 'algo' = {config.algo!r} is invalid for {config.env!r}: FOP's soft "
            "values need discrete actions"
        )
    return FOPNets(
        actor=RecurrentAgent(config.hidden_dim, env.n_actions),
        critic=FeedForwardCritic(config.hidden_dim, env.n_actions),
        mixer=FOPMixer(env.num_agents, config.fop_heads, config.mixing_embed_dim),
        n_agents=env.num_agents,
        n_actions=env.n_actions,
        soft_values_over_available=config.fop_soft_values == "available",
    )


# ----- the ε-mixed policy -----------------------------------------------------------------
def exploration(config: Config) -> LinearSchedule:
    """ε's schedule: the release's linear ``DecayThenFlatSchedule``
    (``components/epsilon_schedules.py`` lines 21-24), 1 → 0.05 over 5e4 steps."""
    return LinearSchedule(config.epsilon_start, config.epsilon_finish, config.epsilon_anneal_steps)


def mixed_policy(logits: Array, eps: Array) -> Array:
    """``(1 − ε) softmax(logits) + ε/|A|`` over every action (the controller's "epsilon
    floor", ``controllers/basic_controller.py`` lines 39-48 with ``mask_before_softmax``
    False): ``logits [..., A] -> [..., A]``."""
    return (1.0 - eps) * jax.nn.softmax(logits, axis=-1) + eps / logits.shape[-1]


def learner_policy(probs: Array, avail: Array, fill: float) -> Array:
    """The release's masking of ``probs [..., A]`` in the learner: unavailable entries set to
    ``fill``, renormalised, then set to 1e-10. ``fill`` is 1e-10 for the actor loss
    (``learners/fop_learner.py`` lines 64-66) and 0 for the next actions of the critic target
    (lines 130-132). The constants carry no gradient, as the release's in-place writes."""
    probs = jnp.where(avail, probs, fill)
    probs = probs / jnp.sum(probs, axis=-1, keepdims=True)
    return jnp.where(avail, probs, UNAVAILABLE_PROB)


def acting_log_probs(logits: Array, avail: Array, eps: Array) -> Array:
    """Log-probabilities of the release's exploring action choice, ``[..., A]``
    (``components/action_selectors.py`` lines 45-59): the ε-mixed policy with unavailable
    actions zeroed is sampled (renormalised), and then, with probability ε, replaced by an
    action drawn uniformly from the available ones::

        p(a) = ε avail(a)/n_avail + (1 − ε) avail(a) π^ε(a) / Σ_b avail(b) π^ε(b)

    (ε enters twice, as in the release). Unavailable actions get ``-inf``. Computed in log
    space, so that ε = 0 (the plain softmax policy) stays finite.
    """
    avail = avail | ~jnp.any(avail, axis=-1, keepdims=True)  # a row with none: any action
    log_pi = jax.nn.log_softmax(logits, axis=-1)
    log_mixed = jnp.logaddexp(jnp.log1p(-eps) + log_pi, jnp.log(eps / logits.shape[-1]))
    log_mixed = jnp.where(avail, log_mixed, -jnp.inf)
    log_sampled = log_mixed - jax.nn.logsumexp(log_mixed, axis=-1, keepdims=True)
    n_avail = jnp.sum(avail, axis=-1, keepdims=True)
    log_uniform = jnp.where(avail, jnp.log(eps) - jnp.log(n_avail), -jnp.inf)
    return jnp.logaddexp(log_uniform, jnp.log1p(-eps) + log_sampled)


def make_fop_act(nets: FOPNets, epsilon: LinearSchedule):
    """The ``act`` of FOP (see ``ignt_jax.algos.base.ActFn``): exploring, a draw from
    :func:`acting_log_probs` at ε(t_env) (the release's selector reads ε at the episode's
    starting ``t_env``, ``runners/episode_runner.py``); greedy, the most probable available
    action (``action_selectors.py`` lines 51-52, ``test_greedy``)."""

    def act(params, hidden, obs, last_action, avail, key, t_env, explore: bool):
        x = agent_inputs(obs, last_action)
        hidden, logits = agent_step(nets.actor, params["actor"], hidden, x)
        if explore:
            log_p = acting_log_probs(logits, avail, epsilon(t_env))
            actions = jax.random.categorical(key, log_p, axis=-1)
        else:
            actions = jnp.argmax(masked_logits(logits, avail), axis=-1)
        return actions, hidden

    return act


# ----- the critics ------------------------------------------------------------------------
def critic_inputs(obs: Array) -> Array:
    """``obs [..., N, O] -> [..., N, O + N]``: ``obs ‖ agent id``, no last action
    (``modules/critics/fop.py`` lines 28-43). :func:`agent_inputs` with an empty action."""
    return agent_inputs(obs, jnp.zeros((*obs.shape[:-1], 0), obs.dtype))


def critic_values(nets: FOPNets, q_params, obs: Array) -> Array:
    """Every critic's ``Q_i(o_i, ·)``: ``q_params`` stacked ``[C, ...]`` -> ``[C, ..., N, A]``."""
    x = critic_inputs(obs)
    return jax.vmap(lambda p: nets.critic.apply(p, x))(q_params)


def mixed_values(
    nets: FOPNets,
    mixer_params,
    q_all: Array,
    actions: Array,
    state: Array,
    avail: Array,
    alpha: Array,
) -> Array:
    """Every critic's ``Q_tot`` at ``actions [..., N]``: ``q_all [C, ..., N, A]``,
    ``mixer_params [C, ...]`` -> ``[C, ...]``. Soft values over every action as the release
    (``learners/fop_learner.py`` lines 153-154, 173-174; ``fop_soft_values: available``
    restricts them to the available ones)."""
    onehot = jax.nn.one_hot(actions, nets.n_actions)
    over = avail if nets.soft_values_over_available else None

    def one(params, q):
        vs = soft_value(q, alpha, over)
        return nets.mixer.apply(params, gather_actions(q, actions), vs, state, onehot)

    return jax.vmap(one)(mixer_params, q_all)


# ----- the losses -------------------------------------------------------------------------
def actor_loss(
    nets: FOPNets,
    actor_params: dict,
    log_alpha: Array,
    critic_params: dict,
    ep: Episode,
    alpha: Array,
    eps: Array,
    *,
    tune_alpha: bool,
    ent_target: float,
) -> tuple[Array, dict[str, Array]]:
    """``learners/fop_learner.py`` ``train_actor`` (lines 44-89) on time-major episodes:
    ``Σ_a π(α log π − min_c Q_c)`` per agent and step, its masked mean over steps *and agents*
    (the mask repeated per agent, line 50; line 83); the critics held fixed. Plus the
    temperature loss towards ``ent_target`` when ``tune_alpha`` (``alpha_mode: auto``, not in
    the release)."""
    B = ep.reward.shape[1]
    h0 = jnp.zeros((B, nets.n_agents, nets.actor.hidden_dim))
    logits, _ = unroll(nets.actor, actor_params, episode_inputs(ep)[:-1], h0)
    pi = learner_policy(mixed_policy(logits, eps), ep.avail[:-1], UNAVAILABLE_PROB)
    log_pi = jnp.log(jnp.maximum(pi, _TINY))
    q = jnp.min(critic_values(nets, jax.lax.stop_gradient(critic_params["q"]), ep.obs[:-1]), 0)
    per_agent = jnp.sum(pi * (alpha * log_pi - q), axis=-1)  # [T, B, N], every action (line 81)
    agent_mask = ep.mask.astype(jnp.float32)[..., None]
    loss = masked_mean(per_agent, agent_mask)
    entropy = -jnp.sum(pi * log_pi, axis=-1)
    alpha_loss = 0.0
    if tune_alpha:
        alpha_loss = -log_alpha * jax.lax.stop_gradient(
            masked_mean(ent_target - entropy, agent_mask)
        )
    return loss + alpha_loss, {
        "actor_loss": loss,
        "entropy": masked_mean(entropy, agent_mask),
    }


def critic_loss(
    nets: FOPNets,
    critic_params: dict,
    target_critic: dict,
    actor_params: dict,
    ep: Episode,
    key: Array,
    alpha: Array,
    eps: Array,
    *,
    gamma: float,
    td_lambda: float,
) -> tuple[Array, dict[str, Array]]:
    """``learners/fop_learner.py`` ``train_critic`` (lines 105-191) on time-major episodes:
    the sum over critics of each one's masked MSE to the one target ``y`` (module docstring);
    each critic's gradient is its own loss's."""
    B = ep.reward.shape[1]
    mask = ep.mask.astype(jnp.float32)
    h0 = jnp.zeros((B, nets.n_agents, nets.actor.hidden_dim))
    logits, _ = unroll(nets.actor, actor_params, episode_inputs(ep), h0)
    # Next actions from the ε-mixed policy at t+1 (lines 129-146); log π of masked steps is 0
    # (line 145).
    pi_next = learner_policy(mixed_policy(logits[1:], eps), ep.avail[1:], 0.0)
    next_actions = jax.random.categorical(key, jnp.log(pi_next), axis=-1)  # [T, B, N]
    log_pi_next = jnp.log(gather_actions(pi_next, next_actions))
    log_pi_next = jnp.where(ep.mask[..., None], log_pi_next, 0.0)
    target_q = critic_values(nets, target_critic["q"], ep.obs[1:])
    next_q = mixed_values(
        nets,
        target_critic["mixer"],
        target_q,
        next_actions,
        ep.state[1:],
        ep.avail[1:],
        alpha,
    )  # [C, T, B] (lines 148-162)
    returns = td_lambda_targets(
        ep.reward, ep.terminated, ep.mask, jnp.min(next_q, axis=0), gamma, td_lambda
    )  # line 165
    targets = jax.lax.stop_gradient(returns - alpha * jnp.mean(log_pi_next, axis=-1))  # line 166
    q_all = critic_values(nets, critic_params["q"], ep.obs[:-1])
    q_tot = mixed_values(
        nets,
        critic_params["mixer"],
        q_all,
        ep.actions,
        ep.state[:-1],
        ep.avail[:-1],
        alpha,
    )  # lines 168-180
    return critics_td_loss(q_tot, targets, mask), {
        "td_error_abs": masked_mean(jnp.abs(q_tot[0] - targets), mask),
        "q_taken": masked_mean(q_tot[0], mask),
        "target_mean": masked_mean(targets, mask),
    }


# ----- the update -------------------------------------------------------------------------
@dataclass(frozen=True)
class FOPOptimizers:
    """The release's three optimisers (``learners/fop_learner.py`` lines 40-42): the actor's
    (``lr``) and one per critic with its mixer (``c_lr``), each RMSprop clipped on its own
    gradient norm; ``critic`` runs vmapped over the stacked critics, so each is clipped on its
    own. ``log_alpha``: Adam, for ``alpha_mode: auto`` (not in the release)."""

    actor: optax.GradientTransformation
    critic: optax.GradientTransformation
    log_alpha: optax.GradientTransformation

    def init(self, params: dict) -> dict:
        return {
            "actor": self.actor.init(params["actor"]),
            "critic": jax.vmap(self.critic.init)(params["critic"]),
            "log_alpha": self.log_alpha.init(params["log_alpha"]),
        }


def make_fop_optimizers(config: Config) -> FOPOptimizers:
    return FOPOptimizers(
        actor=make_optimizer(config, config.actor_lr),
        critic=make_optimizer(config, config.lr),
        log_alpha=optax.adam(3e-4),
    )


def apply_step(opt: optax.GradientTransformation, grads, state, params, per_critic: bool = False):
    """One step of ``opt``: ``-> (params, state)``; ``per_critic`` vmaps it over the leading
    critic axis (each critic's own clipping and RMSprop statistics)."""
    update = jax.vmap(opt.update) if per_critic else opt.update
    updates, state = update(grads, state, params)
    return optax.apply_updates(params, updates), state


def fop_update(
    nets: FOPNets,
    opts: FOPOptimizers,
    learner: LearnerState,
    episodes: Episode,
    key: Array,
    t_env: Array,
    *,
    gamma: float,
    td_lambda: float,
    alpha_schedule: Temperature,
    epsilon: LinearSchedule,
    ent_target: float,
) -> tuple[LearnerState, dict[str, Array]]:
    """One release update (``learners/fop_learner.py`` ``train``, lines 98-100): the actor
    step, then the critics' step with next actions from the stepped actor. The
    hyperparameters are arguments (:func:`update_hyperparameters` reads them from a config)."""
    ep = time_major(episodes)
    params, opt_state = learner.params, learner.opt_state
    alpha = jax.lax.stop_gradient(temperature(alpha_schedule, params["log_alpha"], t_env))
    eps = epsilon(t_env)

    def actor_objective(actor_and_alpha):
        return actor_loss(
            nets,
            actor_and_alpha["actor"],
            actor_and_alpha["log_alpha"],
            params["critic"],
            ep,
            alpha,
            eps,
            tune_alpha=alpha_schedule.tuned,
            ent_target=ent_target,
        )

    own = {"actor": params["actor"], "log_alpha": params["log_alpha"]}
    grads, actor_metrics = jax.grad(actor_objective, has_aux=True)(own)
    actor, actor_state = apply_step(opts.actor, grads["actor"], opt_state["actor"], own["actor"])
    log_alpha, alpha_state = apply_step(
        opts.log_alpha, grads["log_alpha"], opt_state["log_alpha"], own["log_alpha"]
    )

    def critic_objective(critic):
        return critic_loss(
            nets,
            critic,
            learner.target_params["critic"],
            actor,
            ep,
            key,
            alpha,
            eps,
            gamma=gamma,
            td_lambda=td_lambda,
        )

    (c_loss, critic_metrics), grads = jax.value_and_grad(critic_objective, has_aux=True)(
        params["critic"]
    )
    critic, critic_state = apply_step(
        opts.critic, grads, opt_state["critic"], params["critic"], per_critic=True
    )
    new_params = {"actor": actor, "critic": critic, "log_alpha": log_alpha}
    new_state = {"actor": actor_state, "critic": critic_state, "log_alpha": alpha_state}
    metrics = actor_metrics | critic_metrics
    metrics |= {
        "loss": c_loss + metrics["actor_loss"],
        "critic_loss": c_loss,
        "alpha": alpha,
        "epsilon": eps,
    }
    return learner.replace(params=new_params, opt_state=new_state), metrics


def update_hyperparameters(config: Config, env: Env) -> dict:
    """:func:`fop_update`'s keyword arguments from ``config``: the soft actor-critics' and ε's
    schedule."""
    return soft_hyperparameters(config, env) | {"epsilon": exploration(config)}


def make_fop(config: Config, env: Env) -> Algorithm:
    nets = make_fop_nets(config, env)
    hyper = update_hyperparameters(config, env)
    opts = make_fop_optimizers(config)
    n = env.num_agents

    def init(key: Array) -> LearnerState:
        key_actor, key_q, key_mixer, key_torch = jax.random.split(key, 4)
        h = jnp.zeros((1, n, config.hidden_dim))
        obs = jnp.zeros((1, n, env.obs_dim))
        mixer_args = (jnp.zeros((1, n)), jnp.zeros((1, n)), jnp.zeros((1, env.state_dim)))
        onehot = jnp.zeros((1, n, env.n_actions))
        params = {
            "actor": nets.actor.init(key_actor, h, agent_inputs(obs, onehot)),
            "critic": {
                "q": jax.vmap(lambda k: nets.critic.init(k, critic_inputs(obs)))(
                    jax.random.split(key_q, config.n_critics)
                ),
                "mixer": jax.vmap(lambda k: nets.mixer.init(k, *mixer_args, onehot))(
                    jax.random.split(key_mixer, config.n_critics)
                ),
            },
            "log_alpha": jnp.log(jnp.float32(config.alpha_start))
            if config.alpha_mode == "auto"
            else jnp.zeros(()),
        }
        params = initialise_as(config, params, key_torch)
        return LearnerState(params=params, target_params=params, opt_state=opts.init(params))

    def update(learner: LearnerState, episodes: Episode, key: Array, t_env: Array):
        return fop_update(nets, opts, learner, episodes, key, t_env, **hyper)

    return Algorithm(
        init=init,
        init_hidden=zero_hidden(n, config.hidden_dim),
        act=make_fop_act(nets, hyper["epsilon"]),
        update=update,
        target_update_interval=config.target_update_interval,
    )
