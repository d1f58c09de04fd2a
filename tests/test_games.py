"""The one-step games: payoffs, flags, the differential game's optima and basins, jit/vmap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.games import QTRAN_PAYOFF, DifferentialGame, MatrixGame


def test_matrix_payoffs_and_flags():
    env = MatrixGame()
    obs, state = env.reset(jax.random.key(0))
    assert obs.shape == (2, 1) and env.global_state(state).shape == (env.state_dim,)
    assert env.n_actions == 3 and env.avail_actions(state).all()
    expected = np.array([[8, -12, -12], [-12, 0, 0], [-12, 0, 0]], np.float32)
    step = jax.jit(env.step)
    for a in range(3):
        for b in range(3):
            _, nxt, reward, done, info = step(jax.random.key(1), state, jnp.array([a, b]))
            assert float(reward) == expected[a, b]
            np.testing.assert_array_equal(info["agent_rewards"], [expected[a, b]] * 2)
            assert bool(done) and bool(info["terminated"]) and not bool(info["truncated"])
            assert int(nxt.time) == 1
    assert env.optimum == 8.0 and env.optimal_actions == (0, 0)
    assert env.payoff == QTRAN_PAYOFF
    # out-of-range actions are clipped (the env-wide rule)
    _, _, reward, _, _ = step(jax.random.key(1), state, jnp.array([-4, 9]))
    assert float(reward) == expected[0, 2]


def test_matrix_custom_payoff_and_errors():
    env = MatrixGame(payoff=[[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    assert [s.n for s in env.agent_action_spaces] == [3, 2]
    _, state = env.reset(jax.random.key(0))
    assert env.avail_actions(state).tolist() == [[True, True, True], [True, True, False]]
    assert float(env.step(jax.random.key(0), state, jnp.array([2, 1]))[2]) == 6.0
    with pytest.raises(ValueError, match="payoff"):
        MatrixGame(payoff=[1.0, 2.0])
    with pytest.raises(ValueError, match="shape"):
        env.step(jax.random.key(0), state, jnp.array([0, 1, 1]))


def test_differential_optima_and_flags():
    env = DifferentialGame()
    assert env.global_optimum == (5.0, 5.0) and env.local_optimum == (-5.0, -5.0)
    np.testing.assert_allclose(env.reward_fn(jnp.array([[5.0], [5.0]])), 10.0, rtol=1e-6)
    np.testing.assert_allclose(env.reward_fn(jnp.array([-5.0, -5.0])), 5.0, rtol=1e-6)
    # both are local maxima: the reward drops in every direction
    for centre, value in ((env.global_optimum, 10.0), (env.local_optimum, 5.0)):
        for d in ([0.3, 0], [0, -0.3], [0.2, 0.2], [-0.2, 0.1]):
            assert float(env.reward_fn(jnp.array(centre) + jnp.array(d))) < value
    # far away the reward is ~0; the reward is the larger bump, not the sum
    assert float(env.reward_fn(jnp.array([10.0, -10.0]))) < 1e-2
    _obs, state = env.reset(jax.random.key(0))
    _, _nxt, reward, done, info = jax.jit(env.step)(
        jax.random.key(1), state, jnp.array([[5.0], [5.0]])
    )
    assert float(reward) == pytest.approx(10.0)
    assert bool(info["terminated"]) and not bool(info["truncated"]) and bool(done)
    np.testing.assert_allclose(info["agent_rewards"], [10.0, 10.0], rtol=1e-6)
    # actions outside [-10, 10] are clipped: 50 acts as 10
    np.testing.assert_allclose(
        env.reward_fn(jnp.array([50.0, -3.0])), env.reward_fn(jnp.array([10.0, -3.0]))
    )
    with pytest.raises(TypeError):
        env.step(jax.random.key(0), state, jnp.array([[1], [2]]))


def test_differential_basins():
    """Normalised gradient ascent (decaying steps) from a 20x20 grid of starts over the box:
    the wide local bump attracts most of it, the narrow global one ~15%."""
    env = DifferentialGame()
    grid = np.stack(np.meshgrid(np.linspace(-9.5, 9.5, 20), np.linspace(-9.5, 9.5, 20)), -1)
    grid = grid.reshape(-1, 2)
    grad = jax.grad(env.reward_fn)

    @jax.jit
    def ascend(u):
        def body(k, u):
            g = grad(u)
            step = 0.5 * 0.995**k
            return jnp.clip(u + step * g / (jnp.linalg.norm(g) + 1e-12), -10.0, 10.0)

        return jax.vmap(lambda x: jax.lax.fori_loop(0, 1500, body, x))(u)

    ends = np.asarray(ascend(jnp.asarray(grid, jnp.float32)))
    to_global = np.linalg.norm(ends - np.array(env.global_optimum), axis=-1) < 0.1
    to_local = np.linalg.norm(ends - np.array(env.local_optimum), axis=-1) < 0.1
    assert np.all(to_global | to_local)  # every start ends at one of the two optima
    assert 0.05 < to_global.mean() < 0.25  # the narrow global basin
    assert to_local.mean() > 0.75  # the wide local basin
    d_global = np.linalg.norm(grid - np.array(env.global_optimum), axis=-1)
    d_local = np.linalg.norm(grid - np.array(env.local_optimum), axis=-1)
    assert np.all(to_global[d_global < 3.0])
    assert np.all(to_local[d_local < 10.0])


def test_registry_jit_vmap():
    assert {"games:matrix", "games:differential"} <= set(envs.names())
    m = envs.make("games:matrix", payoff=[[1.0, 0.0], [0.0, 2.0]])
    assert m.optimum == 2.0
    d = envs.make("games:differential", local_sigma=3.0)
    assert d.local_sigma == 3.0
    with pytest.raises(ValueError, match="no parameter"):
        envs.make("games:matrix", n_agents=3)
    env = envs.make("games:matrix")
    keys = jax.random.split(jax.random.key(0), 9)
    actions = jnp.array([[a, b] for a in range(3) for b in range(3)], jnp.int32)

    @jax.jit
    def run(keys, actions):
        _obs, state = jax.vmap(env.reset)(keys)
        return jax.vmap(env.step)(keys, state, actions)

    _, _, rewards, done, _ = run(keys, actions)
    np.testing.assert_array_equal(rewards.reshape(3, 3), np.array(QTRAN_PAYOFF, np.float32))
    assert bool(done.all())
    wrapped = envs.AutoReset(envs.make("games:differential"))
    _, state = wrapped.reset(jax.random.key(0))
    _obs, state, _reward, done, info = jax.jit(wrapped.step)(
        jax.random.key(1), state, jnp.zeros((2, 1))
    )
    assert bool(done) and int(state.time) == 0 and info["final_obs"].shape == (2, 1)
    assert info["final_avail_actions"].shape == (2, 1)  # continuous: all-True [N, 1]


@pytest.mark.parametrize(
    ("payoff", "says"),
    [
        ([[1.0, 2.0], [3.0]], "row 0 has 2 entries, row 1 has 1"),
        ([[1.0], [2.0, 3.0, 4.0]], "row 1 has 3"),
        ([[1.0, 2.0], 3.0], "row 1 is float"),
        ([[1.0, "a"], [2.0, 3.0]], "could not convert"),
        ([[1.0, [2.0]], [3.0, 4.0]], "inhomogeneous"),
        ("ab", "got str"),
        ([[1.0, 2.0], [3.0, np.inf]], "finite"),
        ([[]], "non-empty"),
    ],
)
def test_matrix_bad_payoff_is_a_one_line_error_at_construction(payoff, says):
    with pytest.raises(ValueError, match="payoff") as err:
        envs.make("games:matrix", payoff=payoff)
    message = str(err.value)
    assert says in message and "\n" not in message
    # raised by the check itself, not a numpy error chained under it
    assert err.value.__cause__ is None
    assert err.value.__context__ is None or err.value.__suppress_context__


def test_differential_non_finite_actions_follow_the_env_rule():
    """NaN -> 0 (inside [-10, 10]) and +-inf -> the bounds: the reward is the closed form at
    the image, computed here in numpy."""
    env = DifferentialGame()
    _, state = env.reset(jax.random.key(0))

    def closed_form(u1: float, u2: float) -> float:
        u = np.array([u1, u2])
        g = 10.0 * np.exp(-np.sum((u - 5.0) ** 2) / 2.0)
        loc = 5.0 * np.exp(-np.sum((u + 5.0) ** 2) / (2.0 * 4.0**2))
        return float(max(g, loc))

    cases = [((np.nan, np.nan), (0.0, 0.0)), ((np.inf, -np.inf), (10.0, -10.0))]
    cases.append(((np.nan, np.inf), (0.0, 10.0)))
    for sent, image in cases:
        _, _, reward, _, _ = env.step(jax.random.key(1), state, np.array(sent)[:, None])
        assert np.isfinite(float(reward))
        assert float(reward) == pytest.approx(closed_form(*image), rel=1e-5, abs=1e-30)
