"""Every agent's alternatives (FOP's soft values, the exact actor loss) evaluated a slice of time
steps at a time without gradient (``over_time``): the same losses and gradients as all steps at
once, in memory bounded by ``ALTERNATIVES_SLICE_BYTES``; and FOP's soft values computed alone
(``own_soft_values``) equal to those of the whole alternatives."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ignt_jax.algos import mac
from ignt_jax.algos.common import episode_inputs
from ignt_jax.algos.episode import time_major
from ignt_jax.config import Config
from ignt_jax.nn.networks import unroll
from tests.inline_envs import SMALL_NETS, CountdownEnv, learner_and_batch
from tests.test_actor_estimators import with_random_transform

ENV = CountdownEnv(max_steps=5, terminate_at=None)  # 5 steps: slices of 2 leave a remainder


def setup(algo: str, estimator: str, **over):
    config = Config(algo=algo, env="inline", actor_estimator=estimator, **SMALL_NETS, **over)
    _, learner, episodes = learner_and_batch(config, ENV)
    params = with_random_transform(learner.params, jax.random.PRNGKey(3))
    return config, params, time_major(episodes)


def losses_and_grads(config, params, ep):
    nets, hyper = mac.make_nets(config, ENV), mac.loss_hyperparameters(config, ENV)

    def loss(p):
        return mac.mac_losses(
            nets, p, p["critic"], ep, jax.random.PRNGKey(5), jnp.int32(0), **hyper
        )

    (_, metrics), grads = jax.jit(jax.value_and_grad(loss, has_aux=True))(params)
    return metrics, grads


def all_at_once(per_step, nets, critic, features, u, state, avail, alpha, slots=None):
    """The reference: every step at once, with the gradient left in."""
    return per_step(nets, critic, features, u, state, avail, alpha)


def test_sliced_alternatives_give_the_same_losses_and_gradients(monkeypatch):
    # FOP's structure with the exact actor loss: both uses (the soft values, the alternatives)
    config, params, ep = setup("fop_ignt", "exact")
    # One step's alternatives are 4 x 2 x 3 x 2 x 8 floats (B N A N width) = 1.5 KB: slices of 2.
    monkeypatch.setattr(mac, "ALTERNATIVES_SLICE_BYTES", 2 * 4 * 4 * 2 * 3 * 2 * 8)
    sliced_metrics, sliced_grads = losses_and_grads(config, params, ep)
    monkeypatch.setattr(mac, "over_time", all_at_once)
    metrics, grads = losses_and_grads(config, params, ep)
    for name in ("loss", "critic_loss", "actor_loss", "q_taken"):
        np.testing.assert_allclose(sliced_metrics[name], metrics[name], rtol=1e-5, atol=1e-6)
    flat_sliced, flat = jax.tree.leaves(sliced_grads), jax.tree.leaves(grads)
    assert any(np.abs(g).max() > 0 for g in flat)  # the comparison is not of zeros
    for a, b in zip(flat_sliced, flat):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)


def step_inputs(config, params, ep):
    """``(nets, (critic 0, features [5, B, N, H], one-hot taken actions, state, avail, α))``."""
    nets = mac.make_nets(config, ENV)
    critic = jax.tree.map(lambda x: x[0], params["critic"])
    inputs = episode_inputs(ep)
    h0 = jnp.zeros((inputs.shape[1], ENV.num_agents, config.hidden_dim))
    features = unroll(nets.encoder, critic["encoder"], inputs, h0)[0][:-1]  # [5, B, N, H]
    u = jax.nn.one_hot(ep.actions, nets.action_width)
    return nets, (critic, features, u, ep.state[:-1], ep.avail[:-1], jnp.float32(0.4))


def test_slices_cover_every_step_with_a_remainder(monkeypatch):
    nets, args = step_inputs(*setup("fop_ignt", "sample"))
    whole = jax.jit(lambda *a: mac.own_action_values(nets, *a))(*args)
    for slice_bytes in (1, 2 * 4 * 4 * 2 * 3 * 2 * 8, 2**40):  # 1 step, 2 steps (2+2+1), all
        monkeypatch.setattr(mac, "ALTERNATIVES_SLICE_BYTES", slice_bytes)
        sliced = jax.jit(lambda *a: mac.over_time(mac.own_action_values, nets, *a))(*args)
        for got, want in zip(sliced, whole):
            assert got.shape == want.shape
            np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize(
    "over",
    [{}, {"fop_soft_values": "available", "transform_order": "reverse", "transform_passes": 2}],
)
def test_soft_values_alone_equal_those_of_the_whole_alternatives(over):
    """``own_soft_values`` reads only slot ``i`` of agent ``i``'s transformed alternatives; its
    ``V_i`` are ``own_action_values``' (every slot, the mixer run), transform away from the
    identity, over every action and over the available ones."""
    nets, args = step_inputs(*setup("fop_ignt", "sample", **over))
    alone = jax.jit(lambda *a: mac.own_soft_values(nets, *a))(*args)
    whole = jax.jit(lambda *a: mac.own_action_values(nets, *a)[2])(*args)
    assert alone.shape == whole.shape == args[1].shape[:-1]
    assert np.std(np.asarray(whole)) > 1e-3  # the values differ across steps and agents
    np.testing.assert_allclose(alone, whole, rtol=1e-5, atol=1e-5)


def test_soft_value_slices_are_sized_by_their_own_slot(monkeypatch):
    """The soft values hold one slot of each alternative, the whole alternatives all ``N``:
    within the same bytes a soft-value slice takes about ``N`` times the steps."""
    monkeypatch.setattr(mac, "ALTERNATIVES_SLICE_BYTES", 2**26)
    lead, n, a, width = (32,), 9, 15, 128  # 1c3s5z, one seed's batch
    # one step of the whole alternatives: 4 bytes x 32 x 9 x 15 x 9 x 128 = 19.9 MB -> 3 steps
    assert mac.slice_steps(120, lead, n, a, width, slots=n) == 3
    # of the soft values' own slots: 2.2 MB -> 30 steps
    assert mac.slice_steps(120, lead, n, a, width, slots=1) == 30
    assert mac.slice_steps(20, lead, n, a, width, slots=1) == 20  # never more than the episode
    assert mac.slice_steps(120, lead, n, a, 2**20, slots=n) == 1  # never fewer than one


@pytest.mark.parametrize("algo, width", [("fop_ignt", 32), ("fop_mac", 8)])
def test_slices_are_sized_by_the_widest_layer_the_alternatives_pass(monkeypatch, algo, width):
    """The transform's ``hidden`` sizes the slices only where there is a transform: X_mac's
    identity has no layers, so its slices are sized by the utility (8 wide here), not by
    ``transform_hidden``."""
    seen = []
    real = mac.slice_steps
    monkeypatch.setattr(mac, "slice_steps", lambda *a: seen.append(a[4]) or real(*a))
    config = Config(algo=algo, env="inline", **{**SMALL_NETS, "transform_hidden": 32})
    _, learner, episodes = learner_and_batch(config, ENV)  # X_mac's identity has no parameters
    nets, args = step_inputs(config, learner.params, time_major(episodes))
    mac.over_time(mac.own_soft_values, nets, *args, slots=1)
    assert seen == [width]
