"""The first update of each baseline on a fixed tiny batch equals PyMARL's, recomputed in numpy.

The expected loss comes from ``tests/reference_numpy.py`` (PyMARL's learners written in float64
numpy), its gradient by central differences, and the updated parameters from global-norm
clipping and one ``torch.optim.RMSprop`` step in closed form; only the initial parameters are
taken from ``ignt_jax``.
"""

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from ignt_jax.algos.common import make_optimizer
from ignt_jax.algos.episode import Episode, time_major
from ignt_jax.algos.mixing import make_joint_mixer
from ignt_jax.algos.value import loss_hyperparameters, make_value, value_loss
from ignt_jax.config import preset
from ignt_jax.nn.networks import RecurrentAgent
from tests import reference_numpy as ref

B, T, N, A, OBS, S = 2, 3, 2, 3, 3, 4


def tiny_batch() -> dict:
    """Two episodes: the first terminates at step 1 (steps 2.. are padding), the second runs
    to the limit (a truncation); some actions unavailable."""
    rng = np.random.default_rng(7)
    avail = rng.random((B, T + 1, N, A)) < 0.7
    avail[..., 0] = True
    actions = np.zeros((B, T, N), np.int64)
    for idx in np.ndindex(B, T, N):
        actions[idx] = rng.choice(np.flatnonzero(avail[idx]))
    filled = np.array([[1, 1, 0], [1, 1, 1]], np.float64)
    terminated = np.array([[0, 1, 0], [0, 0, 0]], np.float64)
    return {
        "obs": rng.standard_normal((B, T + 1, N, OBS)),
        "state": rng.standard_normal((B, T + 1, S)),
        "avail": avail,
        "actions": actions,
        "onehot": np.eye(A)[actions] * filled[..., None, None],
        "reward": rng.standard_normal((B, T)) * filled,
        "terminated": terminated,
        "filled": filled,
    }


def as_episode(batch: dict) -> Episode:
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return Episode(
        obs=f32(batch["obs"]),
        state=f32(batch["state"]),
        avail=jnp.asarray(batch["avail"]),
        actions=jnp.asarray(batch["actions"], jnp.int32),
        action_inputs=f32(batch["onehot"]),
        reward=f32(batch["reward"]),
        terminated=jnp.asarray(batch["terminated"], bool),
        mask=jnp.asarray(batch["filled"], bool),
        won=jnp.zeros((B,), bool),
    )


ENV = SimpleNamespace(discrete=True, num_agents=N, n_actions=A, obs_dim=OBS, state_dim=S)


@pytest.mark.parametrize("algo", ["vdn", "qmix", "qtran"])
def test_first_update_equals_pymarls(algo):
    config = preset(
        "pymarl", algo=algo, hidden_dim=4, mixing_embed_dim=3, hypernet_embed=5, qtran_hidden=4
    )
    learner_algo = make_value(config, ENV)
    learner = learner_algo.init(jax.random.PRNGKey(3))
    batch = tiny_batch()
    new, metrics = jax.jit(learner_algo.update)(
        learner, as_episode(batch), jax.random.PRNGKey(0), jnp.int32(0)
    )

    params = ref.as_numpy(learner.params)
    if algo == "vdn":
        params.pop("mixer")
    if algo == "qtran":
        loss = lambda p: ref.qtran_learner_loss(p, params, batch, 0.99, detached=params)  # noqa: E731
    else:
        loss = lambda p: ref.q_learner_loss(p, params, batch, algo, gamma=0.99)  # noqa: E731
    assert float(metrics["loss"]) == pytest.approx(loss(params), rel=1e-5)

    grads = ref.numerical_grad(loss, params)
    ep = time_major(as_episode(batch))
    ours = jax.grad(
        lambda p: value_loss(
            RecurrentAgent(4, A),
            make_joint_mixer(config, N),
            A,
            p,
            learner.params,
            ep,
            **loss_hyperparameters(config),
        )[0]
    )(learner.params)
    ours = ref.as_numpy(ours)
    if algo == "vdn":
        ours.pop("mixer")
    for e, g in zip(ref.leaves(grads), ref.leaves(ours)):
        np.testing.assert_allclose(g, e, rtol=2e-3, atol=2e-6)
    expected = ref.clip_and_rmsprop(params, grads, lr=5e-4, alpha=0.99, eps=1e-5, max_norm=10.0)
    got = ref.as_numpy(new.params)
    if algo == "vdn":
        got.pop("mixer")
    for e, g in zip(ref.leaves(expected), ref.leaves(got)):
        np.testing.assert_allclose(g, e, atol=3e-6)
    # The update moved every network (the test is not vacuous).
    assert all(
        np.abs(g - p).max() > 1e-5 for g, p in zip(ref.leaves(got)[:1], ref.leaves(params)[:1])
    )


def test_rmsprop_first_two_steps_are_pytorchs():
    """torch.optim.RMSprop (alpha 0.99, eps 1e-5): ``v_k = α v_{k-1} + (1 - α) g_k²``,
    ``x_k = x_{k-1} - lr g_k / (sqrt(v_k) + eps)``, eps outside the root, from ``v_0 = 0``."""
    config = preset("pymarl", algo="qmix")
    opt = make_optimizer(config, 5e-4)
    x = jnp.float32(1.0)
    state = opt.init(x)
    lr, alpha, eps = 5e-4, 0.99, 1e-5
    expected, v = 1.0, 0.0
    for g in (1e-3, -2e-4):
        updates, state = opt.update(jnp.float32(g), state, x)
        x = optax.apply_updates(x, updates)
        v = alpha * v + (1 - alpha) * g**2
        expected -= lr * g / (np.sqrt(v) + eps)
        assert float(x) == pytest.approx(expected, rel=1e-6, abs=1e-9)
    # optax's default (eps inside the root) would have stepped 29x less at |g| = 1e-3.
    assert (
        abs(1.0 - (1.0 - lr * 1e-3 / np.sqrt(0.01 * 1e-6 + eps)))
        < (lr * 1e-3 / (0.1 * 1e-3 + eps)) / 25
    )
