"""IGNT-MAC's actors on the critic's recurrent torso (``actor_torso: critic``): the actors are
a head on the first critic's encoder features, trained by the actor loss alone while the
critic loss alone trains the encoder; saved policies carry the encoder they read."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import serialization

import envs
from ignt_jax.algos import make_algorithm
from ignt_jax.algos.episode import time_major
from ignt_jax.algos.mac import loss_hyperparameters, mac_losses, make_nets
from ignt_jax.config import Config, ConfigError
from ignt_jax.policy import load_policy, policy_path, save_policy
from ignt_jax.training.loop import seed_keys
from ignt_jax.training.rollout import run_episodes
from tests.test_algorithms_smoke import SMALL, check_metrics, train_two_chunks

SHARED = dict(SMALL, actor_torso="critic")


@pytest.mark.parametrize("algo", ["vdn_ignt", pytest.param("fop_mac", marks=pytest.mark.slow)])
def test_actors_on_the_critic_torso_train(algo):
    config = Config(algo=algo, env="mpe:cooperative_navigation", **SHARED)
    check_metrics(train_two_chunks(config))


def test_the_actor_loss_moves_the_head_and_not_the_shared_encoder():
    config = Config(algo="vdn_ignt", env="mpe:cooperative_navigation", actor_estimator="sample",
                    **SHARED)  # fmt: skip
    env = envs.make(config.env)
    algo = make_algorithm(config, env)
    learner = algo.init(jax.random.key(0))
    assert set(learner.params["actor"]["params"]) == {"embed", "head"}  # no GRU of its own
    episodes = run_episodes(
        env, algo.act, algo.init_hidden, learner.params, jax.random.key(1), 4, jnp.int32(0), True
    )
    nets, hyper = make_nets(config, env), loss_hyperparameters(config, env)

    def parts(params):
        _, metrics = mac_losses(
            nets, params, learner.target_params["critic"], time_major(episodes),
            jax.random.key(2), jnp.int32(0), **hyper,
        )  # fmt: skip
        return jnp.stack([metrics["actor_loss"], metrics["critic_loss"]])

    grads = jax.jit(jax.jacrev(parts))(learner.params)  # leaves [2, ...]: actor, critic loss
    actor_grads = jax.tree.map(lambda g: g[0], grads)
    critic_grads = jax.tree.map(lambda g: g[1], grads)
    encoder = lambda g: jax.tree.leaves(g["critic"]["encoder"])  # noqa: E731
    assert all(float(jnp.abs(x).max()) == 0.0 for x in encoder(actor_grads))
    assert max(float(jnp.abs(x).max()) for x in jax.tree.leaves(actor_grads["actor"])) > 0
    assert max(float(jnp.abs(x).max()) for x in encoder(critic_grads)) > 0
    assert all(float(jnp.abs(x).max()) == 0.0 for x in jax.tree.leaves(critic_grads["actor"]))


def test_a_saved_policy_holds_the_encoder_and_acts_as_the_learner(tmp_path):
    config = Config(algo="vdn_ignt", env="mpe:cooperative_navigation", seeds=2, hidden_dim=8,
                    transform_hidden=8, actor_torso="critic")  # fmt: skip
    env = envs.make(config.env)
    algo = make_algorithm(config, env)
    params = jax.vmap(algo.init)(seed_keys(config)).params
    save_policy(tmp_path, 10, config, params)
    payload = serialization.msgpack_restore(policy_path(tmp_path, 10).read_bytes())
    assert set(payload["params"]) == {"actor", "critic"}
    assert set(payload["params"]["critic"]) == {"encoder"}  # no utility, transform or mixer
    policy = load_policy(tmp_path, seed_index=1)
    obs, _ = env.reset(jax.random.PRNGKey(3))
    hidden = policy.reset()
    last = jnp.zeros((1, env.num_agents, env.n_actions))
    avail = jnp.ones((1, env.num_agents, env.n_actions), bool)
    seed1 = jax.tree.map(lambda x: x[1], params)
    actions, want_hidden = None, algo.init_hidden(1)
    for _ in range(3):  # a few steps, so the recurrent state matters
        actions, hidden = policy.act(obs, None, hidden, actions)
        want, want_hidden = algo.act(
            seed1, want_hidden, obs[None], last, avail, jax.random.PRNGKey(0), jnp.int32(10),
            False,
        )  # fmt: skip
        np.testing.assert_array_equal(np.asarray(actions), np.asarray(want[0]))
        np.testing.assert_allclose(np.asarray(hidden), np.asarray(want_hidden[0]), rtol=1e-6)
        last = jax.nn.one_hot(want, env.n_actions)


def test_an_unknown_torso_is_refused():
    with pytest.raises(ConfigError, match="actor_torso"):
        Config(algo="vdn_ignt", actor_torso="shared")


@pytest.mark.parametrize("algo", ["vdn", "fop"])
def test_the_critic_torso_is_refused_outside_ignt_mac(algo):
    with pytest.raises(ConfigError, match="actor_torso"):
        Config(algo=algo, actor_torso="critic")
