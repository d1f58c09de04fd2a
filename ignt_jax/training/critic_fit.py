"""Fit an IGNT-MAC critic to a one-step game's reward by regression (the representational test).

On a one-step game the soft critic's target is the reward itself, so how well ``Q_jt(τ, F(u))``
can match ``r(u)`` on uniformly random joint actions shows what a critic structure can
represent: with the identity transform a VDN-structured critic is additive and cannot fit the
non-monotonic matrix game; with IGNT it can (what relaxing IGM means, docs/design.md §3.1).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import optax

from envs.core import Env
from ignt_jax.algos.mac import init_critic, joint_value, make_nets, own_action_values
from ignt_jax.config import Config
from ignt_jax.nn.networks import agent_inputs

Array = jax.Array


def sample_joint_actions(env: Env, key: Array, n: int) -> tuple[Array, Array]:
    """``n`` uniformly random joint actions: ``(critic input u [n, N, w], env actions)``.

    Discrete: uniform over each agent's available actions, ``u`` one-hot. Continuous: env
    actions uniform on the box, ``u`` their pre-squash value (``arctanh`` of the box-scaled
    action, as :func:`ignt_jax.training.rollout.to_env_actions` inverts).
    """
    _, state = env.reset(jax.random.PRNGKey(0))
    if env.discrete:
        logits = jnp.where(env.avail_actions(state), 0.0, -jnp.inf)
        actions = jax.random.categorical(key, logits, axis=-1, shape=(n, env.num_agents))
        return jax.nn.one_hot(actions, env.n_actions), actions
    lows = jnp.array([s.low for s in env.agent_action_spaces])[:, None]
    highs = jnp.array([s.high for s in env.agent_action_spaces])[:, None]
    frac = jax.random.uniform(key, (n, env.num_agents, env.action_dim), minval=0.001, maxval=0.999)
    env_actions = lows + frac * (highs - lows)
    return jnp.arctanh(2.0 * frac - 1.0), env_actions


def fit_joint_critic(
    config: Config,
    env: Env,
    key: Array,
    steps: int = 3000,
    batch: int = 256,
    lr: float = 3e-3,
) -> tuple[Callable[[Array], Array], dict]:
    """Regress the critic of ``config`` (an ``*_ignt`` / ``*_mac`` algo) onto ``r(u)``.

    Returns ``(predict, params)`` where ``predict(u [..., N, w]) -> Q_jt [...]``.
    """
    nets = make_nets(config, env)
    key_init, key_data = jax.random.split(key)
    critic = init_critic(nets, key_init, env.obs_dim, env.state_dim)
    obs, state = env.reset(jax.random.PRNGKey(0))
    global_state = env.global_state(state)
    x = agent_inputs(obs, jnp.zeros((env.num_agents, nets.action_width)))
    h0 = jnp.zeros((env.num_agents, config.hidden_dim))
    alpha = jnp.float32(config.alpha_finish)

    def predict_with(critic: dict, u: Array) -> Array:
        _, features = nets.encoder.apply(critic["encoder"], h0, x)
        features = jnp.broadcast_to(features, (*u.shape[:-2], *features.shape))
        s = jnp.broadcast_to(global_state, (*u.shape[:-2], global_state.shape[-1]))
        vs = None
        if config.mixer == "fop":  # FOP's soft values over each agent's own alternatives
            avail = jnp.broadcast_to(env.avail_actions(state), u.shape)
            _, _, vs = own_action_values(nets, critic, features, u, s, avail, alpha)
        return joint_value(nets, critic, features, u, s, vs).q_jt

    reward_of = jax.vmap(lambda a: env.step(jax.random.PRNGKey(0), state, a)[2])
    optimizer = optax.adam(lr)

    def train_step(carry, key):
        critic, opt_state = carry
        u, env_actions = sample_joint_actions(env, key, batch)
        rewards = reward_of(env_actions)
        loss, grads = jax.value_and_grad(lambda c: jnp.mean((predict_with(c, u) - rewards) ** 2))(
            critic
        )
        updates, opt_state = optimizer.update(grads, opt_state, critic)
        return (optax.apply_updates(critic, updates), opt_state), loss

    (critic, _), _ = jax.jit(
        lambda c: jax.lax.scan(
            train_step, (c, optimizer.init(c)), jax.random.split(key_data, steps)
        )
    )(critic)
    return jax.jit(lambda u: predict_with(critic, u)), critic
