"""Twin critics of the actor-critics: FOP's structure trains two, targets and actors take the
minimum; one critic is the special case."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ignt_jax.algos import make_algorithm
from ignt_jax.algos.episode import time_major
from ignt_jax.algos.mac import loss_hyperparameters, mac_losses, make_nets
from ignt_jax.config import Config, ConfigError
from tests.inline_envs import SMALL_NETS, CountdownEnv, learner_and_batch

SMALL = SMALL_NETS


@pytest.mark.parametrize(
    ("algo", "critics", "expected"),
    [
        ("fop", 0, 2),
        ("fop", 1, 1),
        ("fop_ignt", 0, 2),
        ("fop_mac", 0, 2),
        ("vdn_ignt", 0, 1),
        ("qtran_ignt", 0, 1),
        ("fop_ignt", 1, 1),
        ("vdn_ignt", 2, 2),
    ],
)
def test_number_of_critics_follows_the_reference(algo, critics, expected):
    config = Config(algo=algo, env="inline", critics=critics, **SMALL)
    assert config.n_critics == expected
    learner = jax.jit(make_algorithm(config, CountdownEnv()).init)(jax.random.PRNGKey(0))
    critic = learner.params["critic"]
    sizes = {leaf.shape[0] for leaf in jax.tree.leaves(critic)}
    assert sizes == {expected}
    if expected == 2:  # each critic has its own initialisation
        leaves = jax.tree.leaves(critic)
        assert any(not np.allclose(leaf[0], leaf[1]) for leaf in leaves)


@pytest.mark.parametrize("critics", [3, -1])
def test_bad_number_of_critics_names_the_field(critics):
    with pytest.raises(ConfigError, match="'critics'"):
        Config(algo="fop_ignt", critics=critics)


def test_value_based_methods_have_one_q_network():
    with pytest.raises(ConfigError, match="'critics'"):
        Config(algo="qmix", critics=2)


@pytest.mark.parametrize("algo", ["vdn_ignt", "fop_ignt"])
def test_targets_and_actor_use_the_lower_critic(algo):
    """Two critics where the second is the first shifted up by ``δ`` per agent utility: the
    minimum is the first everywhere, so the targets and the actor loss are the one-critic ones
    and the critic loss adds the shifted critic's error to the first's."""
    env = CountdownEnv(max_steps=6, terminate_at=None)
    one = Config(algo=algo, env="inline", critics=1, **SMALL)
    two = one.replace(critics=2)
    _, learner, episodes = learner_and_batch(one, env)
    ep = time_major(episodes)
    delta = 0.75

    def shifted(critic):  # raise every utility Q_i by delta
        out = critic["utility"]["params"]["out"]
        bias = out["bias"] + delta
        return critic | {
            "utility": {"params": critic["utility"]["params"] | {"out": out | {"bias": bias}}}
        }

    shifted_critic = shifted(learner.params["critic"])
    stacked = jax.tree.map(
        lambda a, b: jnp.concatenate([a, b]), learner.params["critic"], shifted_critic
    )
    params_two = learner.params | {"critic": stacked}
    nets = make_nets(one, env)
    key, t_env = jax.random.PRNGKey(2), jnp.int32(0)

    def losses(config):
        hyper = loss_hyperparameters(config, env)
        return jax.jit(lambda p, t: mac_losses(nets, p, t, ep, key, t_env, **hyper)[1])

    m1 = losses(one)(learner.params, learner.params["critic"])
    m2 = losses(two)(params_two, stacked)
    np.testing.assert_allclose(m2["actor_loss"], m1["actor_loss"], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(m2["td_error_abs"], m1["td_error_abs"], rtol=1e-5, atol=1e-6)
    # Each critic is fitted to the same target: the loss of two is the first's plus that of
    # the shifted one alone (its Q_jt is the first's + N·δ, for VDN and for FOP's mixer, whose
    # Σ V_i moves by N·δ while every Q_i − V_i stays).
    m_shifted = losses(one)(learner.params | {"critic": shifted_critic}, learner.params["critic"])
    np.testing.assert_allclose(
        m2["critic_loss"], m1["critic_loss"] + m_shifted["critic_loss"], rtol=1e-5
    )
    np.testing.assert_allclose(
        m_shifted["q_taken"], m1["q_taken"] + env.num_agents * delta, rtol=1e-5, atol=1e-5
    )


@pytest.mark.parametrize(
    ("algo", "condition_on_state"),
    [
        ("qmix_ignt", False),
        ("qtran_ignt", False),
        ("fop_ignt", False),
        ("qmix_ignt", True),
    ],
)
def test_alternatives_are_the_joint_values_of_each_switched_action(algo, condition_on_state):
    """``own_action_values`` shares the features and the state over a step's N x A alternatives
    (broadcast, not copied); each entry must still be ``Q_jt`` at the joint action with agent
    ``i`` switched to ``a`` (FOP's soft values held fixed), and ``own_q`` that agent's utility."""
    import envs
    from ignt_jax.algos.mac import init_critic, joint_value, own_action_values

    env = envs.make("mpe:cooperative_navigation")
    config = Config(algo=algo, transform_condition_on_state=condition_on_state, **SMALL)
    nets = make_nets(config, env)
    keys = jax.random.split(jax.random.PRNGKey(3), 6)
    critic = init_critic(nets, keys[0], env.obs_dim, env.state_dim)
    # Random parameters everywhere (IGNT's output layers start at zero, F = identity).
    leaves, tree = jax.tree.flatten(critic)
    noise = jax.random.split(keys[1], len(leaves))
    critic = jax.tree.unflatten(
        tree, [x + 0.5 * jax.random.normal(k, x.shape) for x, k in zip(leaves, noise)]
    )
    b, n, a = 4, env.num_agents, env.n_actions
    features = jax.random.normal(keys[2], (b, n, config.hidden_dim))
    u = jax.nn.one_hot(jax.random.randint(keys[3], (b, n), 0, a), a)
    state = jax.random.normal(keys[4], (b, env.state_dim))
    avail = jnp.ones((b, n, a), bool)
    q_alt, own_q, vs = own_action_values(nets, critic, features, u, state, avail, 0.3)
    assert q_alt.shape == own_q.shape == (b, n, a)
    # Every switched joint action at once: [N(i), A(a), B, N, A].
    switched = jnp.stack(
        [jnp.stack([u.at[:, i].set(jax.nn.one_hot(c, a)) for c in range(a)]) for i in range(n)]
    )
    value = joint_value(nets, critic, features, switched, state, vs)  # leaves [N, A, B, ...]
    own = jnp.stack([value.qs[i, :, :, i] for i in range(n)])  # [N, A, B]
    np.testing.assert_allclose(q_alt, jnp.moveaxis(value.q_jt, 2, 0), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(own_q, jnp.moveaxis(own, 2, 0), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("algo", ["qmix_ignt", "fop_ignt"])
def test_onehot_gathers_leave_the_losses_and_gradients_unchanged(algo, monkeypatch):
    """The transform's row gathers for one-hot actions (``onehot_index``) against the plain
    matmuls (``onehot_index`` returning None, the formula before): the same losses, metrics
    and gradients on a fixed batch, with a transform away from the identity."""
    import ignt_jax.algos.mac as mac

    env = CountdownEnv(max_steps=4, terminate_at=None)
    config = Config(algo=algo, env="inline", **SMALL)
    _, learner, episodes = learner_and_batch(config, env)
    transform = learner.params["critic"]["transform"]["params"]
    rng = np.random.default_rng(0)
    transform = {k: v + 0.3 * rng.standard_normal(v.shape) for k, v in transform.items()}
    params = learner.params | {
        "critic": learner.params["critic"] | {"transform": {"params": transform}}
    }
    nets, ep = make_nets(config, env), time_major(episodes)

    def loss(p):
        return mac_losses(
            nets,
            p,
            p["critic"],
            ep,
            jax.random.PRNGKey(4),
            jnp.int32(0),
            **loss_hyperparameters(config, env),
        )

    (value, metrics), grads = jax.value_and_grad(loss, has_aux=True)(params)
    monkeypatch.setattr(mac, "onehot_index", lambda nets, u: None)
    (value_mm, metrics_mm), grads_mm = jax.value_and_grad(loss, has_aux=True)(params)
    np.testing.assert_allclose(value, value_mm, rtol=1e-5)
    for k in metrics:
        np.testing.assert_allclose(metrics[k], metrics_mm[k], rtol=1e-4, atol=1e-6, err_msg=k)
    for a, b in zip(jax.tree.leaves(grads), jax.tree.leaves(grads_mm)):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)
