"""The actor's gradient estimators of IGNT-MAC (``config.actor_estimator``): Eq. 15's exact
per-agent expectation, Eq. 16's single-sample score function and its baselined form.

Unbiasedness is checked against the true gradient of the objective on a problem small enough
to enumerate: two agents with two available actions each (4 joint actions), where
``∇ E_{u~π}[α Σ_i log π_i(u_i) − Q_jt(τ, F(u))]`` is differentiated in closed form.
"""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from ignt_jax.algos import make_algorithm
from ignt_jax.algos.common import episode_inputs
from ignt_jax.algos.episode import time_major
from ignt_jax.algos.mac import (
    joint_value,
    loss_hyperparameters,
    mac_losses,
    make_nets,
    own_action_values,
)
from ignt_jax.algos.soft import Temperature, temperature
from ignt_jax.config import ACTOR_ESTIMATORS, Config
from ignt_jax.nn.losses import masked_mean
from ignt_jax.nn.networks import categorical_log_probs, unroll
from tests.inline_envs import SMALL_NETS, CountdownEnv, learner_and_batch

ENV = CountdownEnv(max_steps=4, terminate_at=None)
N_DRAWS = 4000
Z_MAX = 5.0  # per coordinate: |mean of the draws − truth| ≤ 5 standard errors (+ 1e-6)


def with_random_transform(params: dict, key) -> dict:
    """``F`` away from the identity (its output layers start at zero): otherwise ``Q_jt`` is
    additive in the agents' actions for VDN and agent ``i``'s alternatives would not depend on
    the others' actions at all."""
    transform = params["critic"]["transform"]["params"]
    keys = jax.random.split(key, 2)
    transform = transform | {
        "w3": 0.7 * jax.random.normal(keys[0], transform["w3"].shape),
        "b3": 0.3 * jax.random.normal(keys[1], transform["b3"].shape),
    }
    critic = params["critic"] | {"transform": {"params": transform}}
    return params | {"critic": critic}


def problem(algo: str, estimator: str = "exact"):
    config = Config(algo=algo, env="inline", actor_estimator=estimator, **SMALL_NETS)
    _, learner, episodes = learner_and_batch(config, ENV)
    params = with_random_transform(learner.params, jax.random.PRNGKey(7))
    return config, params, time_major(episodes)


def loss_of(config: Config, env, ep):
    """``mac_losses``' total loss as a function of the parameters and the key (targets: the
    critic itself)."""
    nets, hyper = make_nets(config, env), loss_hyperparameters(config, env)
    return lambda p, key: mac_losses(nets, p, p["critic"], ep, key, jnp.int32(0), **hyper)[0]


def true_gradient(config: Config, params: dict, ep):
    """``∇`` of the objective, its expectation over the 4 available joint actions written out."""
    nets = make_nets(config, ENV)
    alpha = temperature(Temperature.of(config), params["log_alpha"], jnp.int32(0))
    inputs = episode_inputs(ep)
    h0 = jnp.zeros((ep.reward.shape[1], nets.n_agents, nets.encoder.hidden_dim))
    feats = jax.vmap(lambda enc: unroll(nets.encoder, enc, inputs, h0)[0][:-1])(
        params["critic"]["encoder"]
    )
    state, avail = ep.state[:-1], ep.avail[:-1]

    def q_at(u):  # min over the critics of Q_jt(τ, F(u)), FOP's soft values at u itself
        def one(critic, f):
            vs = None
            if config.mixer == "fop":
                vs = own_action_values(nets, critic, f, u, state, avail, alpha)[2]
            return joint_value(nets, critic, f, u, state, vs).q_jt

        return jnp.min(jax.vmap(one)(params["critic"], feats), axis=0)

    joint = list(itertools.product((0, 1), repeat=nets.n_agents))  # action 2 is unavailable
    qs = [q_at(jnp.broadcast_to(jax.nn.one_hot(jnp.array(u), 3), avail.shape)) for u in joint]

    def objective(actor):
        out, _ = unroll(nets.actor, actor, inputs, h0)
        log_p = categorical_log_probs(out[:-1], avail)  # [T, B, N, A]
        total = 0.0
        for u, q in zip(joint, qs):
            log_pi = jnp.stack([log_p[..., i, a] for i, a in enumerate(u)], axis=-1)
            total = total + jnp.exp(jnp.sum(log_pi, -1)) * (alpha * jnp.sum(log_pi, -1) - q)
        return masked_mean(total, ep.mask.astype(jnp.float32))

    return jax.grad(objective)(params["actor"])


def draws(config, params, ep, n=N_DRAWS):
    keys = jax.random.split(jax.random.PRNGKey(3), n)
    loss = loss_of(config, ENV, ep)

    def gradient(key):  # the actor's: the critic's loss does not reach it
        return jax.grad(lambda actor: loss(params | {"actor": actor}, key))(params["actor"])

    grads = jax.jit(jax.vmap(gradient))(keys)
    return np.concatenate([np.asarray(g).reshape(n, -1) for g in jax.tree.leaves(grads)], 1)


def flat(tree):
    return np.concatenate([np.asarray(g).ravel() for g in jax.tree.leaves(tree)])


@pytest.mark.parametrize(
    ("algo", "estimator"),
    [
        ("vdn_ignt", "exact"),
        ("vdn_ignt", "sample"),
        ("qmix_ignt", "sample_baseline"),
        pytest.param("qtran_ignt", "exact", marks=pytest.mark.slow),
        pytest.param("qtran_ignt", "sample", marks=pytest.mark.slow),
        pytest.param("fop_ignt", "sample", marks=pytest.mark.slow),
        # Each estimator once by default (above); the other critic structures in the slow run.
        pytest.param("fop_ignt", "sample_baseline", marks=pytest.mark.slow),
    ],
)
def test_mean_estimator_gradient_is_the_true_gradient(algo, estimator):
    config, params, ep = problem(algo, estimator)
    truth = flat(true_gradient(config, params, ep))
    g = draws(config, params, ep)
    mean, se = g.mean(0), g.std(0) / np.sqrt(len(g))
    assert np.linalg.norm(truth) > 1e-3  # a gradient worth checking
    z = np.abs(mean - truth) / (se + 1e-6)
    assert np.max(z) < Z_MAX, (np.max(z), np.linalg.norm(mean - truth) / np.linalg.norm(truth))


def test_a_biased_weight_fails_the_same_check():
    """The check has power: the score function with the entropy term left out of its weight
    (the gradient of ``−E Q`` alone) is far from the true gradient at the draws' precision."""
    config, params, ep = problem("vdn_ignt", "sample")
    truth = flat(true_gradient(config, params, ep))
    no_entropy = flat(
        true_gradient(config.replace(alpha_start=1e-9, alpha_finish=1e-9), params, ep)
    )
    se = draws(config, params, ep, 1000).std(0) / np.sqrt(N_DRAWS)
    assert np.max(np.abs(no_entropy - truth) / (se + 1e-6)) > 3 * Z_MAX


@pytest.mark.slow
def test_fops_exact_holds_the_soft_values_fixed():
    """With FOP's mixer, ``exact`` keeps ``V_j`` at the sample's over agent ``i``'s
    alternatives (as ``own_action_values`` does), so it is not the true gradient of
    ``E Q_jt(τ, F(u))``, where ``V_j`` moves with ``u_i``; ``sample`` is (test above)."""
    config, params, ep = problem("fop_ignt", "exact")
    truth = flat(true_gradient(config, params, ep))
    g = draws(config, params, ep, 1000)
    z = np.abs(g.mean(0) - truth) / (g.std(0) / np.sqrt(len(g)) + 1e-6)
    assert np.max(z) > Z_MAX


@pytest.fixture(scope="module")
def two_seeds():
    """Two seeds' learners of ``vdn_ignt`` on a 3-step countdown and a batch for each (the
    estimator changes neither the parameters nor the rollout)."""
    config = Config(algo="vdn_ignt", env="inline", **SMALL_NETS)
    env = CountdownEnv(max_steps=3)
    algo, _, episodes = learner_and_batch(config, env, n_episodes=2)
    learners = jax.jit(jax.vmap(algo.init))(jax.random.split(jax.random.PRNGKey(0), 2))
    return env, learners, jax.tree.map(lambda x: jnp.stack([x, x]), episodes)


@pytest.mark.parametrize("estimator", ACTOR_ESTIMATORS)
def test_each_estimator_updates_under_jit_and_vmap(estimator, two_seeds):
    env, learners, batch = two_seeds
    config = Config(algo="vdn_ignt", env="inline", actor_estimator=estimator, **SMALL_NETS)
    update = make_algorithm(config, env).update
    keys = jax.random.split(jax.random.PRNGKey(1), 2)
    new, metrics = jax.jit(jax.vmap(update, in_axes=(0, 0, 0, None)))(
        learners, batch, keys, jnp.int32(0)
    )
    assert np.all(np.isfinite(np.asarray(metrics["loss"])))
    moved = jax.tree.map(
        lambda a, b: np.all(np.any(np.asarray(a) != np.asarray(b), axis=tuple(range(1, a.ndim)))),
        new.params,
        learners.params,
    )
    assert all(jax.tree.leaves(moved["actor"]))  # every seed's actor moved


@pytest.mark.slow
def test_continuous_actions_use_one_pathwise_gradient_for_every_estimator():
    """Continuous: the reparameterised gradient through ``F`` whatever the estimator, so all
    three give the same loss and the same gradients on a fixed batch and key."""
    env = envs.make("mpe:simple_spread", continuous_actions=True)
    grads = []
    for estimator in ACTOR_ESTIMATORS:
        config = Config(
            algo="vdn_ignt",
            env="mpe:simple_spread",
            actor_estimator=estimator,
            env_params={"continuous_actions": True},
            **SMALL_NETS,
        )
        _, learner, episodes = learner_and_batch(config, env, n_episodes=2)
        loss = loss_of(config, env, time_major(episodes))
        grads.append(jax.jit(jax.value_and_grad(loss))(learner.params, jax.random.PRNGKey(2)))
    for value, grad in grads[1:]:
        np.testing.assert_allclose(value, grads[0][0], rtol=1e-6)
        np.testing.assert_allclose(flat(grad), flat(grads[0][1]), rtol=1e-5, atol=1e-7)
