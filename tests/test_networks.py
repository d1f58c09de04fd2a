"""The recurrent unroll: the hoisted, hand-differentiated GRU equals flax's cell step by step."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ignt_jax.nn.networks import (
    RecurrentAgent,
    agent_step,
    categorical_entropy,
    categorical_log_probs,
    unroll,
)

T, B, N, IN, H, OUT = 7, 3, 2, 5, 8, 4


def reference_unroll(module, params, inputs, h0):
    """``lax.scan`` over ``module.apply``: what :func:`unroll` must reproduce."""

    def one_step(h, x):
        h, out = module.apply(params, h, x)
        return h, (out, h)

    _, (outputs, hiddens) = jax.lax.scan(one_step, h0, inputs)
    return outputs, hiddens


@pytest.fixture
def case():
    module = RecurrentAgent(H, OUT)
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    params = module.init(keys[0], jnp.zeros((1, N, H)), jnp.zeros((1, N, IN)))
    # Larger weights than the initialiser's so that the gates leave their linear range.
    params = jax.tree.map(lambda p: 3.0 * p, params)
    inputs = jax.random.normal(keys[1], (T, B, N, IN))
    h0 = 0.5 * jax.random.normal(keys[2], (B, N, H))
    weights = jax.random.normal(keys[3], (T, B, N, OUT))
    return module, params, inputs, h0, weights


def test_unroll_matches_the_flax_cell(case):
    module, params, inputs, h0, _ = case
    out, hid = unroll(module, params, inputs, h0)
    ref_out, ref_hid = reference_unroll(module, params, inputs, h0)
    assert out.shape == (T, B, N, OUT) and hid.shape == (T, B, N, H)
    np.testing.assert_allclose(out, ref_out, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(hid, ref_hid, rtol=1e-5, atol=1e-6)


def test_the_acting_step_is_the_flax_cell_and_continues_the_unroll(case):
    """Acting (``agent_step``) and learning (``unroll``) are one forward pass: a step equals
    ``module.apply`` on any leading axes, and stepping through an episode gives the unroll's
    outputs and hidden states."""
    module, params, inputs, h0, _ = case
    h, out = agent_step(module, params, h0[0], inputs[0, 0])  # leading axes [N] only
    ref_h, ref_out = module.apply(params, h0[0], inputs[0, 0])
    np.testing.assert_allclose(out, ref_out, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(h, ref_h, rtol=1e-5, atol=1e-6)
    outs, hids = unroll(module, params, inputs, h0)
    h = h0
    for t in range(T):
        h, out = agent_step(module, params, h, inputs[t])
        np.testing.assert_allclose(out, outs[t], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(h, hids[t], rtol=1e-5, atol=1e-6)


def test_unroll_gradients_match_autodiff(case):
    module, params, inputs, h0, weights = case

    def loss(fn):
        def value(params, inputs, h0):
            out, hid = fn(module, params, inputs, h0)
            # Both outputs carry gradient, as in the learners (QTRAN reads the hidden states).
            return jnp.sum(weights * out) + jnp.sum(jnp.sin(hid))

        return jax.grad(value, argnums=(0, 1, 2))

    ours = loss(unroll)(params, inputs, h0)
    ref = loss(reference_unroll)(params, inputs, h0)
    for a, b in zip(jax.tree.leaves(ours), jax.tree.leaves(ref), strict=True):
        np.testing.assert_allclose(a, b, rtol=2e-4, atol=1e-5)


def test_unroll_under_jit_and_vmap_over_parameters(case):
    module, params, inputs, h0, weights = case
    stacked = jax.tree.map(lambda p: jnp.stack([p, -0.5 * p]), params)
    grad = jax.jit(
        jax.vmap(jax.grad(lambda p: jnp.sum(weights * unroll(module, p, inputs, h0)[0])))
    )(stacked)
    for k, p in enumerate([params, jax.tree.map(lambda p: -0.5 * p, params)]):
        ref = jax.grad(lambda p: jnp.sum(weights * reference_unroll(module, p, inputs, h0)[0]))(p)
        for a, b in zip(jax.tree.leaves(grad), jax.tree.leaves(ref), strict=True):
            np.testing.assert_allclose(a[k], b, rtol=2e-4, atol=1e-5)


def test_categorical_entropy_counts_the_available_actions_only():
    logits = np.array([[0.3, -1.2, 2.0, 0.7], [5.0, 1.0, -3.0, 0.0]], np.float32)
    avail = np.array([[True, False, True, True], [False, True, False, False]])
    got = categorical_entropy(categorical_log_probs(jnp.asarray(logits), avail), avail)
    # By hand: the softmax over the available logits alone, -sum p log p.
    expected = []
    for row, mask in zip(logits, avail):
        z = np.exp(row[mask] - row[mask].max())
        p = z / z.sum()
        expected.append(-np.sum(p * np.log(p)))
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6)
    assert float(got[1]) == 0.0  # one available action: a certain policy
