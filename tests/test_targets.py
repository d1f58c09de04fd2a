"""Hand-computed TD(λ) targets on a small padded batch (time-major [T=4, B=2])."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ignt_jax.nn.targets import one_step_targets, td_lambda_targets
from tests.release_formulas import release_td_lambda

GAMMA = 0.9
# column 0: an episode of 3 steps that terminates at t=2, then one padded step;
# column 1: an episode of 2 steps truncated by the time limit (term 0), then two padded steps.
REWARDS = np.array([[1.0, 1.0], [2.0, 1.0], [3.0, 0.0], [0.0, 0.0]])
TERM = np.array([[0, 0], [0, 0], [1, 0], [0, 0]], bool)
MASK = np.array([[1, 1], [1, 1], [1, 0], [0, 0]], np.float32)
NEXT_V = np.array([[10.0, 5.0], [20.0, 6.0], [30.0, 7.0], [40.0, 8.0]])

# By hand (see the formula in td_lambda_targets' docstring):
EXPECTED = {
    # λ = 0: r + γ (1 - term) V'
    0.0: [[10.0, 5.5], [20.0, 6.4], [3.0, 6.3], [36.0, 7.2]],
    # λ = 1: col 0: 3; 2 + .9*3 = 4.7; 1 + .9*4.7 = 5.23.  col 1: G_1 = 1 + .9*V_2(=6) = 6.4
    # (truncated: mask_2 = 0, so bootstrap from V), G_0 = 1 + .9*6.4 = 6.76
    1.0: [[5.23, 6.76], [4.7, 6.4], [3.0, 6.3], [36.0, 7.2]],
    # λ = .8: col 0: G_1 = 2 + .9(.2*20 + .8*3) = 7.76, G_0 = 1 + .9(.2*10 + .8*7.76) = 8.3872
    #         col 1: G_1 = 6.4, G_0 = 1 + .9(.2*5 + .8*6.4) = 6.508
    0.8: [[8.3872, 6.508], [7.76, 6.4], [3.0, 6.3], [36.0, 7.2]],
}


@pytest.mark.parametrize("lam", [0.0, 1.0, 0.8])
def test_hand_values(lam):
    out = td_lambda_targets(REWARDS, TERM, MASK, NEXT_V, GAMMA, lam)
    assert out.shape == (4, 2)
    np.testing.assert_allclose(out, EXPECTED[lam], rtol=1e-5)
    assert bool(jnp.all(jnp.isfinite(out)))


def test_lambda_zero_is_one_step():
    np.testing.assert_allclose(
        td_lambda_targets(REWARDS, TERM, MASK, NEXT_V, GAMMA, 0.0),
        one_step_targets(REWARDS, TERM, NEXT_V, GAMMA),
        rtol=1e-6,
    )


def test_no_bootstrap_across_termination():
    """Changing what follows a terminated step (its V and the padding) leaves the episode alone."""
    other_v = NEXT_V.copy()
    other_v[2:, 0] = [-1e3, 1e3]
    rewards = REWARDS.copy()
    rewards[3, 0] = 77.0
    for lam in (0.0, 0.8, 1.0):
        a = td_lambda_targets(REWARDS, TERM, MASK, NEXT_V, GAMMA, lam)
        b = td_lambda_targets(rewards, TERM, MASK, other_v, GAMMA, lam)
        np.testing.assert_allclose(a[:3, 0], b[:3, 0], rtol=1e-6)


def test_truncation_bootstraps_from_last_value():
    """Column 1 is cut by the time limit: G_1 = r_1 + γ V(s_2) for every λ, and V(s_2) matters."""
    for lam in (0.0, 0.5, 1.0):
        out = td_lambda_targets(REWARDS, TERM, MASK, NEXT_V, GAMMA, lam)
        np.testing.assert_allclose(out[1, 1], 1.0 + GAMMA * 6.0, rtol=1e-6)
        v = NEXT_V.copy()
        v[1, 1] = 16.0
        out2 = td_lambda_targets(REWARDS, TERM, MASK, v, GAMMA, lam)
        np.testing.assert_allclose(out2[1, 1] - out[1, 1], GAMMA * 10.0, rtol=1e-5)


def test_jit_vmap_and_extra_dims():
    f = jax.jit(td_lambda_targets)
    lams = jnp.array([0.0, 0.8, 1.0])
    out = jax.vmap(lambda lam: f(REWARDS, TERM, MASK, NEXT_V, GAMMA, lam))(lams)
    for k, lam in enumerate([0.0, 0.8, 1.0]):
        np.testing.assert_allclose(out[k], EXPECTED[lam], rtol=1e-5)
    # trailing batch dims [T, B, 3]
    tile = lambda x: np.repeat(x[..., None], 3, axis=-1)  # noqa: E731
    out3 = f(tile(REWARDS), tile(TERM), tile(MASK), tile(NEXT_V), GAMMA, 0.8)
    assert out3.shape == (4, 2, 3)
    np.testing.assert_allclose(out3[..., 2], EXPECTED[0.8], rtol=1e-5)
    with pytest.raises(ValueError, match="shape"):
        td_lambda_targets(REWARDS, TERM, MASK[:3], NEXT_V, GAMMA, 0.8)


@pytest.mark.parametrize("lam", [0.0, 0.8, 1.0])
def test_release_recursion_on_real_steps(lam):
    """On every real step, the reference's λ-return (the FOP release's target, TD(λ) with λ 0.8,
    ``src/config/algs/fop.yaml`` line 17) equals ours: episodes that terminate early (padding
    after), at the last step, or run to the time limit unterminated (the reference's
    truncations are full length; it bootstraps there from ``Q(s_T)``)."""
    rng = np.random.default_rng(3)
    steps = 5
    lengths, ends = np.array([2, 5, 5]), np.array([True, True, False])  # B = 3
    mask = np.arange(steps)[None] < lengths[:, None]
    term = np.zeros((3, steps))
    term[np.arange(3)[ends], lengths[ends] - 1] = 1.0
    rewards = rng.normal(size=(3, steps)) * mask
    q = rng.normal(size=(3, steps + 1))  # Q(s_0), ..., Q(s_T)
    want = release_td_lambda(rewards, term, mask.astype(float), q, GAMMA, lam)
    got = td_lambda_targets(rewards.T, term.T, mask.T, q[:, 1:].T, GAMMA, lam).T
    np.testing.assert_allclose(np.asarray(got)[mask], want[mask], rtol=1e-5)
