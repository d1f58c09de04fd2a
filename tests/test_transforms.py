"""Contract tests for the IGNT transform (docs/design.md §6.3, paper Eq. 8)."""

import distrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ignt_jax.nn import transforms
from ignt_jax.nn.transforms import IGNT

CASES = [
    # n_agents, action_dim, passes, order, cond_dim
    (2, 2, 1, "forward", 0),
    (3, 2, 2, "alternate", 0),
    (3, 3, 2, "reverse", 4),
    (4, 1, 1, "forward", 2),
    (1, 2, 2, "alternate", 3),
    (5, 2, 3, "alternate", 2),
]


# Every case with separate g/h trunks, two with a shared one (the trunk changes only how g
# and h are computed, not the flow around them).
TRUNK_CASES = [(*c, False) for c in CASES] + [(*c, True) for c in CASES[1:3]]


def _random_params(module, seed, u, cond, scale=1.0):
    """Random weights of the module's shapes, drawn with numpy: the real init has zero output
    layers (F starts as the identity), and numpy keeps the tests free of PRNG compiles."""
    shapes = jax.eval_shape(module.init, jax.random.key(0), u, cond)
    rng = np.random.default_rng(seed)

    def draw(leaf):
        fan_in = leaf.shape[-2] if len(leaf.shape) == 5 else 1
        std = scale * 0.3 / np.sqrt(max(fan_in, 1))
        return jnp.asarray(std * rng.standard_normal(leaf.shape), jnp.float32)

    return jax.tree.map(draw, shapes)


def _normal(seed, shape):
    return jnp.asarray(np.random.default_rng(seed).standard_normal(shape), jnp.float32)


def _setup(n, d, passes, order, cond_dim, batch=(), seed=0, hidden=16, shared_trunk=False):
    module = IGNT(
        n_agents=n, action_dim=d, passes=passes, hidden=hidden, order=order,
        shared_trunk=shared_trunk,
    )  # fmt: skip
    u = _normal(seed, (*batch, n, d))
    cond = _normal(seed + 100, (*batch, cond_dim)) if cond_dim else None
    params = _random_params(module, seed + 200, u, cond)
    return module, params, u, cond


@pytest.mark.parametrize("n,d,passes,order,cond_dim,shared_trunk", TRUNK_CASES)
def test_det_one_inverse_and_log_det(n, d, passes, order, cond_dim, shared_trunk):
    """|det J| = 1 (jacfwd), inverse(forward(u)) = u, forward(inverse(u)) = u, log_det = 0."""
    module, params, u, cond = _setup(
        n, d, passes, order, cond_dim, batch=(6,), seed=n + d, shared_trunk=shared_trunk
    )

    @jax.jit
    def run(params, u, cond):
        def flat(x, c):
            return module.apply(params, x.reshape(n, d), c)[0].reshape(-1)

        jac = jax.vmap(jax.jacfwd(flat))(u.reshape(6, -1), cond)
        ut, log_det = module.apply(params, u, cond)
        back = module.apply(params, ut, cond, method=IGNT.inverse)
        # forward(inverse(x)) == x as well, through the module-level helpers
        u_from = transforms.inverse(params, module, u, cond)
        again, _ = transforms.forward(params, module, u_from, cond)
        return jac, ut, log_det, back, again

    jac, ut, log_det, back, again = run(params, u, cond)
    sign, logabsdet = np.linalg.slogdet(np.asarray(jac, np.float64))
    np.testing.assert_allclose(logabsdet, 0.0, atol=1e-4)
    np.testing.assert_array_equal(sign, 1.0)
    # the transform is not trivially the identity under random parameters
    assert float(np.abs(jac - np.eye(n * d)).max()) > 1e-2
    assert ut.shape == u.shape and log_det.shape == (6,)
    assert float(jnp.abs(log_det).max()) < 1e-5
    np.testing.assert_allclose(back, u, atol=1e-4)
    np.testing.assert_allclose(again, u, atol=1e-4)


def _np_mlp(w, x):
    """g(x), h(x): two trunks (w1 [2, in, H]) or one shared by both output layers ([1, ...])."""
    z = np.tanh(np.einsum("i,kih->kh", x, w["w1"]) + w["b1"])
    z = np.tanh(np.einsum("ki,kih->kh", z, w["w2"]) + w["b2"])
    g = z[0] @ w["w3"][0] + w["b3"][0]
    h = z[-1] @ w["w3"][1] + w["b3"][1]
    return g, h


@pytest.mark.parametrize("shared_trunk", [False, True])
@pytest.mark.parametrize("order", ["forward", "reverse", "alternate"])
def test_matches_eq8_by_hand(order, shared_trunk):
    """Recompute F with numpy from Eq. 8, including the context c_i and the agent order."""
    n, d, passes, cond_dim = 3, 2, 2, 2
    module, params, u, cond = _setup(n, d, passes, order, cond_dim, shared_trunk=shared_trunk)
    trunks = params["params"]["w2"].shape[2]
    assert trunks == (1 if shared_trunk else 2) and params["params"]["w3"].shape[2] == 2
    ut, _ = module.apply(params, u, cond)
    w = jax.tree.map(np.asarray, params["params"])
    v = np.array(u, np.float64)
    for p in range(passes):
        rev = order == "reverse" or (order == "alternate" and p == 1)
        for i in reversed(range(n)) if rev else range(n):
            c = np.concatenate([v[[j for j in range(n) if j != i]].reshape(-1), np.asarray(cond)])
            g, t = _np_mlp({k: a[p, i] for k, a in w.items()}, c)
            s = g - g.mean()
            v[i] = v[i] * np.exp(s) + t
    np.testing.assert_allclose(ut, v, rtol=1e-4, atol=1e-5)


def test_action_dim_one_is_a_pure_shift():
    """d = 1: s = g - mean(g) = 0, so every bijection is ũ_i = u_i + h_i(c_i)."""
    u, cond = _normal(0, (4, 3, 1)), _normal(1, (4, 2))
    module = IGNT(3, 1, passes=1, hidden=16)
    params = _random_params(module, 5, u, cond)
    ut, log_det = module.apply(params, u, cond)
    # the first bijection of a forward pass: c_0 = [u_1, u_2, cond]
    w0 = jax.tree.map(lambda a: a[0, 0], params["params"])
    c0 = jnp.concatenate([u[:, 1:].reshape(4, -1), cond], axis=-1)
    s0, t0 = transforms._scale_shift(w0, c0)
    assert float(jnp.abs(s0).max()) == 0.0
    assert float(jnp.abs(t0).max()) > 1e-3
    np.testing.assert_allclose(ut[:, 0], u[:, 0] + t0, rtol=1e-6, atol=1e-6)
    assert float(jnp.abs(log_det).max()) == 0.0


def test_log_density_preserved_under_sampling():
    """A Gaussian sample pushed through F: log p_ũ(ũ) (change of variables) = Σ_i log π_i(u_i)."""
    n, d = 3, 2
    module, params, _, cond = _setup(n, d, 2, "alternate", 3)
    base = distrax.MultivariateNormalDiag(jnp.zeros(d), jnp.full(d, 0.7))
    u = 0.7 * _normal(11, (64, n, d))  # a sample of the product of the individual densities
    ut, log_det = module.apply(params, u, cond)

    def inv_flat(x):
        return module.apply(params, x.reshape(n, d), cond, method=IGNT.inverse).reshape(-1)

    # density of ũ = p_u(F^{-1}(ũ)) |det dF^{-1}/dũ|
    jac = jax.jit(jax.vmap(jax.jacfwd(inv_flat)))(ut.reshape(64, -1))
    log_abs_det_inv = jnp.linalg.slogdet(jac)[1]
    u_back = jax.jit(jax.vmap(inv_flat))(ut.reshape(64, -1)).reshape(64, n, d)
    log_p_ut = base.log_prob(u_back).sum(-1) + log_abs_det_inv
    log_p_u = base.log_prob(u).sum(-1)  # product of the individual densities
    np.testing.assert_allclose(log_p_ut, log_p_u, atol=2e-4)
    assert float(jnp.abs(log_det).max()) < 1e-5  # so log π_jt(ũ) = Σ_i log π_i(u_i) - log_det
    # and the samples really moved
    assert float(jnp.abs(ut - u).mean()) > 1e-2


def test_volume_preserved_monte_carlo():
    """A small cube's image has the cube's volume (finite differences, no autodiff)."""
    n, d = 2, 2
    module, params, _, _ = _setup(n, d, 1, "forward", 0, seed=3)
    # Small cube around a point: its image's volume ~ |det J| * eps^4.
    x0 = jnp.array([[0.3, -0.2], [0.5, 0.1]])
    eps = 1e-2
    corners = jnp.asarray(np.indices((2,) * 4).reshape(4, -1).T * eps, jnp.float32)
    pts = x0.reshape(-1) + corners
    img = jax.vmap(lambda x: module.apply(params, x.reshape(n, d))[0].reshape(-1))(pts)
    edges = np.asarray(img, np.float64)[[8, 4, 2, 1]] - np.asarray(img[0], np.float64)
    vol = abs(float(np.linalg.det(edges)))
    assert abs(vol / eps**4 - 1.0) < 5e-2


def test_init_is_identity_and_trainable():
    """The real init (vmapped over a seed axis): F starts as the exact identity, the seeds
    differ, and the zero output layers get non-zero gradients, so F can leave the identity."""
    n, d = 4, 3
    module = IGNT(n, d, passes=2, hidden=8, order="alternate")
    u, cond = _normal(0, (5, n, d)), _normal(1, (5, 2))

    def loss(p, x):
        y, _ = module.apply(p, x, cond)
        return jnp.sum(jnp.sin(y))

    @jax.jit
    def seeds(keys):
        many = jax.vmap(lambda k: module.init(k, u, cond))(keys)
        out, log_det = jax.vmap(lambda p: module.apply(p, u, cond))(many)
        return many, out, log_det, jax.vmap(jax.grad(loss), in_axes=(0, None))(many, u)

    # rbg keys: threefry's compile is slow on small CPUs; the init code is the same for both
    many, out, log_det, grads = seeds(jax.random.split(jax.random.key(3, impl="rbg"), 2))
    np.testing.assert_array_equal(out, jnp.broadcast_to(u, (2, *u.shape)))
    np.testing.assert_array_equal(log_det, jnp.zeros((2, 5)))
    assert float(jnp.abs(many["params"]["w1"][0] - many["params"]["w1"][1]).max()) > 0
    assert float(jnp.abs(grads["params"]["w3"][0]).sum()) > 0


def test_jit_vmap_grad():
    n, d = 3, 2
    module, params, u, cond = _setup(n, d, 2, "alternate", 2, batch=(6,))
    du, eps = _normal(7, u.shape), 1e-3

    def loss(p, x):
        y, _ = module.apply(p, x, cond)
        return jnp.sum(jnp.sin(y))

    @jax.jit
    def run(params, u):
        ut, ld = module.apply(params, u, cond)
        ut2, ld2 = jax.vmap(lambda x, c: module.apply(params, x, c))(u, cond)
        gp, gu = jax.grad(loss, argnums=(0, 1))(params, u)
        fd = (loss(params, u + eps * du) - loss(params, u - eps * du)) / (2 * eps)
        return ut, ld, ut2, ld2, gp, gu, fd

    ut, ld, ut2, ld2, gp, gu, fd = run(params, u)
    np.testing.assert_allclose(ut, ut2, atol=1e-5)
    np.testing.assert_allclose(ld, ld2, atol=1e-5)
    assert gu.shape == u.shape and bool(jnp.all(jnp.isfinite(gu)))
    assert all(float(jnp.abs(g).sum()) > 0 for g in jax.tree.leaves(gp))
    # the gradient w.r.t. u matches a central finite difference
    np.testing.assert_allclose(float(jnp.sum(gu * du)), float(fd), rtol=2e-2, atol=1e-3)


def test_identity_variant():
    module = IGNT(3, 2, identity=True)
    u = _normal(0, (4, 3, 2))
    params = module.init(jax.random.key(1), u)
    assert jax.tree.leaves(params) == []
    ut, log_det = module.apply(params, u, jnp.ones((4, 5)))
    np.testing.assert_array_equal(ut, u)
    np.testing.assert_array_equal(log_det, jnp.zeros(4))
    np.testing.assert_array_equal(module.apply(params, u, method=IGNT.inverse), u)


def test_bad_arguments():
    u = jnp.zeros((3, 2))
    with pytest.raises(ValueError, match="order"):
        IGNT(3, 2, order="sideways").init(jax.random.key(0), u)
    with pytest.raises(ValueError, match="expects"):
        IGNT(3, 2).init(jax.random.key(0), jnp.zeros((2, 2)))


def test_a_shared_cond_broadcasts_and_equals_its_copies():
    """A cond shared by many joint actions (the actor's alternatives) may come with singleton
    axes: F and F^-1 equal the results with the cond copied out to every joint action."""
    n, d, c = 3, 2, 4
    module = IGNT(n, d, passes=2, hidden=16, order="alternate")
    u = _normal(0, (5, 6, n, d))  # 5 steps x 6 joint actions each
    cond = _normal(1, (5, 1, c))  # one state per step
    params = _random_params(module, 2, u, cond)
    copied = jnp.broadcast_to(cond, (5, 6, c))
    shared_fwd, copied_fwd = module.apply(params, u, cond), module.apply(params, u, copied)
    np.testing.assert_allclose(shared_fwd[0], copied_fwd[0], rtol=1e-6, atol=1e-6)
    inv = module.apply(params, shared_fwd[0], cond, method=IGNT.inverse)
    np.testing.assert_allclose(inv, u, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="broadcast"):  # more leading dims than u has
        module.apply(params, u[0], cond)


def test_vdn_critic_with_ignt_represents_the_matrix_game():
    """Fitted on QTRAN's 9 joint actions, Σ_i Q_i(F(u)_i) reproduces the non-monotonic payoff;
    the additive critic without the transform (identity) cannot (its best MSE is ~50)."""
    import flax.linen as nn
    import optax

    payoff = jnp.array([[8, -12, -12], [-12, 0, 0], [-12, 0, 0]], jnp.float32)
    acts = jnp.array([[a, b] for a in range(3) for b in range(3)])
    u = jax.nn.one_hot(acts, 3)  # [9, N=2, d=3]: discrete actions enter as one-hot vectors
    y = payoff[acts[:, 0], acts[:, 1]]

    class Utility(nn.Module):
        @nn.compact
        def __call__(self, x):  # [..., N, d] -> [..., N]
            return nn.Dense(1)(nn.relu(nn.Dense(32)(x)))[..., 0]

    util, opt = Utility(), optax.adam(3e-3)
    mse = {}
    for identity in (False, True):
        transform = IGNT(2, 3, passes=2, hidden=32, order="alternate", identity=identity)

        def loss(p, transform=transform):
            ut, _ = transform.apply(p["F"], u)
            return jnp.mean((util.apply(p["U"], ut).sum(-1) - y) ** 2)

        @jax.jit
        def fit(key, loss=loss, transform=transform):
            params = {"F": transform.init(key, u), "U": util.init(jax.random.fold_in(key, 1), u)}

            def body(carry, _):
                p, s = carry
                g = jax.grad(loss)(p)
                upd, s = opt.update(g, s, p)
                return (optax.apply_updates(p, upd), s), None

            (params, _), _ = jax.lax.scan(body, (params, opt.init(params)), None, length=2000)
            return loss(params)

        mse[identity] = float(fit(jax.random.key(0, impl="rbg")))
    assert mse[False] < 0.05
    assert mse[True] > 40.0


@pytest.mark.parametrize("n,d,passes,order,cond_dim,shared_trunk", TRUNK_CASES)
def test_onehot_row_gathers_equal_the_matmuls(n, d, passes, order, cond_dim, shared_trunk):
    """``index`` (u = one_hot(index)): the first pass gathers first-layer rows for the slots it
    has not changed yet; ``F(u)``, ``log_det`` and every parameter's gradient are those of
    the plain matmuls."""
    module, params, _, _ = _setup(
        n, d, passes, order, cond_dim, batch=(3, 2), shared_trunk=shared_trunk
    )
    index = jnp.asarray(np.random.default_rng(5).integers(0, d, (3, 2, n)), jnp.int32)
    u = jax.nn.one_hot(index, d)
    cond = _normal(7, (3, 1, cond_dim)) if cond_dim else None  # shared over an axis
    weight = _normal(8, (3, 2, n, d))

    def loss(p, idx):
        ut, log_det = module.apply(p, u, cond, idx)
        return jnp.sum(weight * jnp.tanh(ut)) + jnp.sum(log_det), (ut, log_det)

    (value_mm, (ut_mm, ld_mm)), grad_mm = jax.value_and_grad(loss, has_aux=True)(params, None)
    (value_g, (ut_g, ld_g)), grad_g = jax.value_and_grad(loss, has_aux=True)(params, index)
    np.testing.assert_allclose(ut_g, ut_mm, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ld_g, ld_mm, atol=1e-5)
    np.testing.assert_allclose(value_g, value_mm, rtol=1e-5, atol=1e-5)
    for a, b in zip(jax.tree.leaves(grad_g), jax.tree.leaves(grad_mm)):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize(
    "n, d, cond, expected",
    [
        (3, 5, 0, 64),  # cooperative navigation: 10 inputs
        (8, 14, 0, 128),  # smac:8m: 7 x 14 = 98
        (9, 15, 0, 128),  # smac:1c3s5z: 120
        (10, 18, 0, 256),  # smac:MMM2: 162
        (8, 14, 30, 256),  # 98 + a 30-wide condition = 128 is not wider than 128
        (2, 2, 0, 64),
    ],
)
def test_default_hidden_is_the_narrowest_power_of_two_wider_than_the_input(n, d, cond, expected):
    width = transforms.default_hidden(n, d, cond)
    assert width == expected
    assert width > (n - 1) * d + cond
    assert width == 64 or width // 2 <= (n - 1) * d + cond


def test_transform_hidden_zero_takes_the_input_width_and_a_positive_value_is_kept():
    import envs
    from ignt_jax.algos.mac import make_nets
    from ignt_jax.config import Config

    env = envs.make("smac:8m")
    assert make_nets(Config(algo="vdn_ignt", env="smac:8m"), env).transform.hidden == 128
    on_state = Config(algo="vdn_ignt", env="smac:8m", transform_condition_on_state=True)
    assert make_nets(on_state, env).transform.hidden == 512  # 98 + the 8m state's 168 inputs
    fixed = Config(algo="vdn_ignt", env="smac:8m", transform_hidden=64)
    assert make_nets(fixed, env).transform.hidden == 64


@pytest.mark.parametrize("n,d,passes,order,cond_dim,shared_trunk", TRUNK_CASES)
def test_slot_is_that_slot_of_the_whole_transform(n, d, passes, order, cond_dim, shared_trunk):
    """``IGNT.slot(u, i)`` skips the bijections after agent ``i``'s last one: it equals
    ``F(u)[..., i, :]``, on real vectors and on one-hot ones with their ``index``."""
    module, params, u, cond = _setup(
        n, d, passes, order, cond_dim, batch=(3,), shared_trunk=shared_trunk
    )
    index = jnp.asarray(np.random.default_rng(6).integers(0, d, (3, n)), jnp.int32)
    onehot = jax.nn.one_hot(index, d)
    whole = jax.jit(lambda p, x: module.apply(p, x, cond)[0])
    for x, idx in ((u, None), (onehot, index)):
        full = whole(params, x)
        for i in range(n):
            got = module.apply(params, x, i, cond, idx, method=IGNT.slot)
            np.testing.assert_allclose(got, full[..., i, :], rtol=1e-5, atol=1e-5)
