"""Mixers on fixed inputs and fixed (numpy-drawn) parameters, recomputed by hand in numpy."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ignt_jax.nn.losses import masked_mean, qtran_losses
from ignt_jax.nn.mixers import FOPMixer, QMixer, QTranJoint, VDNMixer, soft_value

N, S, H, A = 3, 4, 5, 2


def _fixed_params(module, *args, seed=0, scale=0.5):
    """The module's parameter tree filled with fixed numpy draws (no PRNG compiles)."""
    shapes = jax.eval_shape(module.init, jax.random.key(0), *args)
    rng = np.random.default_rng(seed)
    return jax.tree.map(lambda s: (scale * rng.standard_normal(s.shape)).astype(np.float32), shapes)


def _dense(p, x):
    return x @ np.asarray(p["kernel"], np.float64) + np.asarray(p["bias"], np.float64)


def _relu(x):
    return np.maximum(x, 0.0)


def _inputs(seed=1, batch=(2,)):
    rng = np.random.default_rng(seed)
    qs = rng.standard_normal((*batch, N)).astype(np.float32)
    state = rng.standard_normal((*batch, S)).astype(np.float32)
    return qs, state


def test_vdn():
    qs = np.array([[1.0, -2.0, 0.5], [3.0, 3.0, 3.0]], np.float32)
    out = VDNMixer().apply({}, qs, np.zeros((2, S)))
    np.testing.assert_allclose(out, [-0.5, 9.0])


@pytest.mark.parametrize("layers", [1, 2])
def test_qmix_by_hand(layers):
    qs, state = _inputs()
    module = QMixer(N, embed_dim=6, hypernet_layers=layers, hypernet_embed=7)
    params = _fixed_params(module, qs, state)
    out = module.apply(params, qs, state)
    p = params["params"]

    def hyper(name, s):
        if layers == 1:
            return _dense(p[name], s)
        return _dense(p[f"{name}_1"], _relu(_dense(p[f"{name}_0"], s)))

    expected = []
    for q, s in zip(qs.astype(np.float64), state.astype(np.float64)):
        w1 = np.abs(hyper("hyper_w_1", s)).reshape(N, 6)
        pre = q @ w1 + _dense(p["hyper_b_1"], s)
        hidden = np.where(pre > 0, pre, np.expm1(pre))  # ELU
        w_final = np.abs(hyper("hyper_w_final", s))
        v = _dense(p["V_1"], _relu(_dense(p["V_0"], s)))[0]
        expected.append(hidden @ w_final + v)
    np.testing.assert_allclose(out, expected, rtol=1e-5, atol=1e-5)


def test_qmix_monotone_and_batch_dims():
    module = QMixer(N)
    rng = np.random.default_rng(3)
    qs = rng.standard_normal((4, 8, N)).astype(np.float32) * 3
    state = rng.standard_normal((4, 8, S)).astype(np.float32)
    grad = jax.jit(
        jax.vmap(jax.grad(lambda p, q, s: module.apply(p, q, s).sum(), argnums=1), (None, 0, 0))
    )
    apply = jax.jit(module.apply)
    for seed in range(3):
        params = _fixed_params(module, qs, state, seed=seed, scale=1.0)
        g = grad(params, qs, state)
        assert g.shape == qs.shape
        assert float(g.min()) >= 0.0
        out = apply(params, qs, state)
        assert out.shape == (4, 8)
        flat = apply(params, qs.reshape(32, N), state.reshape(32, S))
        np.testing.assert_allclose(out.reshape(-1), flat, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="hypernet_layers"):
        QMixer(N, hypernet_layers=3).init(jax.random.key(0), qs, state)


@pytest.mark.parametrize("v_input", ["state", "state_hidden"])
def test_qtran_joint_by_hand(v_input):
    rng = np.random.default_rng(4)
    state = rng.standard_normal((2, S)).astype(np.float32)
    hidden = rng.standard_normal((2, N, H)).astype(np.float32)
    actions = np.eye(A, dtype=np.float32)[np.array([[0, 1, 1], [1, 0, 0]])]  # one-hot [2, N, A]
    module = QTranJoint(N, hidden=8, v_input=v_input)
    params = _fixed_params(module, state, hidden, actions)
    q_jt, v = module.apply(params, state, hidden, actions)
    p = params["params"]

    def mlp(name, x, k):
        for i in range(k):
            x = _dense(p[f"{name}_{i}"], x)
            if i < k - 1:
                x = _relu(x)
        return x

    for b in range(2):
        s = state[b].astype(np.float64)
        ha = np.concatenate([hidden[b], actions[b]], -1).astype(np.float64)
        code = mlp("action_encoding", ha, 2).sum(0)
        assert code.shape == (H + A,)
        np.testing.assert_allclose(q_jt[b], mlp("Q", np.concatenate([s, code]), 3)[0], rtol=1e-5)
        v_in = s
        if v_input == "state_hidden":
            v_in = np.concatenate(
                [s, mlp("hidden_encoding", hidden[b].astype(np.float64), 2).sum(0)]
            )
        np.testing.assert_allclose(v[b], mlp("V", v_in, 3)[0], rtol=1e-5, atol=1e-6)
    # continuous (transformed) actions and extra batch dims
    cont = rng.standard_normal((3, 2, N, A)).astype(np.float32)
    q3, v3 = module.apply(
        params, np.broadcast_to(state, (3, 2, S)), np.broadcast_to(hidden, (3, 2, N, H)), cont
    )
    assert q3.shape == v3.shape == (3, 2)
    np.testing.assert_allclose(v3[1], v, rtol=1e-6)


# QTRAN losses on hand numbers; the third entry is padding (mask 0).
LOSS_IN = dict(
    q_jt=np.array([1.0, 2.0, 5.0]),
    v=np.array([0.5, -1.0, 3.0]),
    q_jt_opt=np.array([3.0, 2.0, 9.0]),
    sum_q_chosen=np.array([0.0, 4.0, 1.0]),
    sum_q_opt=np.array([2.0, 4.0, 7.0]),
    td_target=np.array([2.0, 1.0, 100.0]),
    mask=np.array([1.0, 1.0, 0.0]),
)


def test_qtran_losses_by_hand():
    out = qtran_losses(**LOSS_IN)
    # td: ((1-2)² + (2-1)²)/2; opt: ((2-3+.5)² + (4-2-1)²)/2; nopt: (min(0-1+.5,0)² + 0)/2
    np.testing.assert_allclose(out["td"], 1.0, rtol=1e-6)
    np.testing.assert_allclose(out["opt"], 0.625, rtol=1e-6)
    np.testing.assert_allclose(out["nopt"], 0.125, rtol=1e-6)
    np.testing.assert_allclose(out["loss"], 1.0 + 0.625 + 0.1 * 0.125, rtol=1e-6)
    out2 = qtran_losses(**LOSS_IN, opt_coef=2.0, nopt_coef=1.0)
    np.testing.assert_allclose(out2["loss"], 1.0 + 1.25 + 0.125, rtol=1e-6)


def test_qtran_losses_stop_gradients():
    names = list(LOSS_IN)[:-1]
    grads = jax.grad(
        lambda xs: qtran_losses(**xs, mask=LOSS_IN["mask"])["loss"],
    )({k: jnp.asarray(LOSS_IN[k]) for k in names})
    # Q_jt learns from L_td only; the target and Q_jt(opt) are detached
    np.testing.assert_allclose(grads["q_jt"], [-1.0, 1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(grads["td_target"], 0.0)
    np.testing.assert_allclose(grads["q_jt_opt"], 0.0)
    # V: opt (2·err/2) plus 0.1 · nopt (2·min/2)
    np.testing.assert_allclose(grads["v"], [-0.5 - 0.05, 1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(grads["sum_q_opt"], [-0.5, 1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(grads["sum_q_chosen"], [-0.05, 0.0, 0.0], atol=1e-6)


def test_masked_losses_ignore_padding():
    base = qtran_losses(**LOSS_IN)
    other = {k: v.copy() for k, v in LOSS_IN.items()}
    for k in list(other)[:-1]:
        other[k][2] = -1e4
    changed = qtran_losses(**other)
    for k in base:
        np.testing.assert_allclose(changed[k], base[k], rtol=1e-6)
    # [T, B] inputs and an all-padded batch
    tb = {k: np.stack([v, v]) for k, v in LOSS_IN.items()}
    np.testing.assert_allclose(qtran_losses(**tb)["loss"], base["loss"], rtol=1e-6)
    assert float(masked_mean(jnp.ones(3), jnp.zeros(3))) == 0.0
    # A broadcast mask counts every entry it covers: steps 0 and 2 of [3, 2] are real.
    x = jnp.arange(6.0).reshape(3, 2)
    assert float(masked_mean(x, jnp.array([[1.0], [0.0], [1.0]]))) == (0 + 1 + 4 + 5) / 4


def test_fop_mixer_by_hand():
    rng = np.random.default_rng(5)
    qs = rng.standard_normal((2, N)).astype(np.float32)
    vs = (qs + np.abs(rng.standard_normal((2, N)))).astype(np.float32)  # V_i >= Q_i
    state = rng.standard_normal((2, S)).astype(np.float32)
    actions = np.eye(A, dtype=np.float32)[np.array([[0, 1, 1], [1, 0, 1]])]
    heads = 2
    module = FOPMixer(N, n_heads=heads, embed_dim=6)
    params = _fixed_params(module, qs, vs, state, actions)
    out = module.apply(params, qs, vs, state, actions)
    p = params["params"]
    sig = lambda x: 1.0 / (1.0 + np.exp(-x))  # noqa: E731
    for b in range(2):
        s = state[b].astype(np.float64)
        sa = np.concatenate([s, actions[b].reshape(-1)])
        lam = np.zeros(N)
        for h in range(heads):
            key = abs(_dense(p["keys"], s)[h]) + 1e-10
            ag = sig(_dense(p["agents"], s).reshape(heads, N)[h])
            ac = sig(_dense(p["action_sel"], sa).reshape(heads, N)[h])
            lam += key * ag * ac
        v_s = _dense(p["v_1"], _relu(_dense(p["v_0"], s)))[0]
        q, v = qs[b].astype(np.float64), vs[b].astype(np.float64)
        expected = np.sum(lam * (q - v)) + np.sum(v) + v_s
        np.testing.assert_allclose(out[b], expected, rtol=1e-5, atol=1e-5)
        got_lam = module.apply(params, state[b], actions[b], method=FOPMixer.lambda_weights)
        np.testing.assert_allclose(got_lam, lam, rtol=1e-5)
        assert np.all(lam >= 0)
    # the release's stop-gradient: ∂Q_tot/∂Q_i = 1, ∂Q_tot/∂V_i = 0
    gq, gv = jax.grad(lambda q, v: module.apply(params, q, v, state, actions).sum(), (0, 1))(qs, vs)
    np.testing.assert_allclose(gq, 1.0)
    np.testing.assert_allclose(gv, 0.0)
    # extra batch dims
    out3 = module.apply(
        params,
        np.stack([qs] * 3),
        np.stack([vs] * 3),
        np.stack([state] * 3),
        np.stack([actions] * 3),
    )
    assert out3.shape == (3, 2)
    np.testing.assert_allclose(out3[2], out, rtol=1e-6)


def test_soft_value_by_hand():
    q = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0], [5.0, -1.0, 2.0]], np.float32)
    avail = np.array([[True, True, False], [True, True, True], [False, False, False]])
    out = soft_value(q, 0.5, avail)
    np.testing.assert_allclose(out[0], 0.5 * np.log(np.exp(2.0) + np.exp(4.0)), rtol=1e-6)
    np.testing.assert_allclose(out[1], 0.5 * np.log(3.0), rtol=1e-6)
    assert float(out[2]) == 0.0  # no available action (padding)
    np.testing.assert_allclose(
        soft_value(q[:1], 1.0), np.log(np.exp([1.0, 2.0, 3.0]).sum()), rtol=1e-6
    )
    # small α approaches the max over available actions; gradients stay finite
    np.testing.assert_allclose(soft_value(q[:1], 1e-3, avail[:1]), [2.0], atol=1e-5)
    g = jax.grad(lambda x: soft_value(x, 0.5, avail).sum())(q)
    assert bool(jnp.all(jnp.isfinite(g)))
    np.testing.assert_allclose(g[0, 2], 0.0)
    np.testing.assert_allclose(g[0].sum(), 1.0, rtol=1e-6)  # softmax weights
    np.testing.assert_allclose(g[2], 0.0)
