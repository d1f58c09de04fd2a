"""Episode rollouts, the replay buffer, and done handling, on a tiny inline env."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ignt_jax.algos.episode import time_major
from ignt_jax.training.buffer import buffer_add, buffer_init, buffer_sample
from ignt_jax.training.rollout import run_episodes
from tests.inline_envs import CountdownEnv


def random_act(params, hidden, obs, last_action, avail, key, t_env, explore):
    del params, obs, last_action, t_env, explore
    logits = jnp.where(avail, 0.0, -jnp.inf)
    return jax.random.categorical(key, logits, axis=-1), hidden


def init_hidden(batch):
    return jnp.zeros((batch, 2, 4))


def rollout(env, n_envs=3, seed=0):
    return run_episodes(
        env, random_act, init_hidden, None, jax.random.PRNGKey(seed), n_envs, jnp.int32(0), True
    )


def test_terminated_episode_is_masked_and_frozen():
    ep = rollout(CountdownEnv(max_steps=6, terminate_at=3))
    assert ep.obs.shape == (3, 7, 2, 3) and ep.actions.shape == (3, 6, 2)
    np.testing.assert_array_equal(ep.mask[0], [1, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(ep.terminated[0], [0, 0, 1, 0, 0, 0])
    np.testing.assert_array_equal(ep.reward[0], [1, 1, 1, 0, 0, 0])
    # After the end the env is frozen: every later observation equals the final one.
    for t in range(4, 7):
        np.testing.assert_array_equal(ep.obs[:, t], ep.obs[:, 3])
    np.testing.assert_array_equal(ep.obs[:, 3, :, 0], 3.0)  # obs[t] carries time t
    assert not np.any(ep.actions == 2)  # never an unavailable action
    np.testing.assert_array_equal(ep.episode_return, [3, 3, 3])


def test_truncated_episode_runs_to_the_limit_without_termination():
    ep = rollout(CountdownEnv(max_steps=5, terminate_at=None))
    np.testing.assert_array_equal(ep.mask, np.ones((3, 5)))
    np.testing.assert_array_equal(ep.terminated, np.zeros((3, 5)))
    np.testing.assert_array_equal(ep.obs[:, 5, :, 0], 5.0)  # the true final observation


def test_last_action_inputs_are_one_hot_of_actions_and_padding_is_zero():
    ep = rollout(CountdownEnv(max_steps=6, terminate_at=3))
    real = ep.mask[..., None, None]
    np.testing.assert_array_equal(ep.action_inputs, jax.nn.one_hot(ep.actions, 3) * real)
    np.testing.assert_array_equal(ep.actions[:, 3:], 0)  # PyMARL's padding: zeros


class CountingCountdown(CountdownEnv):
    """Reports the time of every state it is stepped from."""

    def __init__(self, seen: list, **kwargs):
        super().__init__(**kwargs)
        self.seen = seen

    def step_env(self, key, state, actions):
        jax.debug.callback(lambda t: self.seen.extend(np.ravel(t).tolist()), state.time)
        return super().step_env(key, state, actions)


def test_rollout_stops_stepping_once_every_episode_is_done():
    seen = []
    env = CountingCountdown(seen, max_steps=50, terminate_at=3)
    ep = jax.jit(lambda key: run_episodes(env, random_act, init_hidden, None, key, 3, 0, True))(
        jax.random.PRNGKey(0)
    )
    assert ep.obs.shape[1] == 51  # the records still cover the episode limit
    # A 50-step scan would also step the frozen envs (from time 3, 47 more times).
    assert sorted(set(seen)) == [0, 1, 2]
    np.testing.assert_array_equal(
        ep.obs[:, 4:], np.broadcast_to(ep.obs[:, 3:4], ep.obs[:, 4:].shape)
    )
    np.testing.assert_array_equal(ep.mask.sum(axis=1), [3, 3, 3])


def test_buffer_ring_insert_and_sample():
    ep = rollout(CountdownEnv(), n_envs=3)
    buf = buffer_init(jax.tree.map(lambda x: x[0], ep), capacity=4)
    buf = buffer_add(buf, ep)
    assert int(buf.size) == 3 and int(buf.insert_pos) == 3
    marked = ep.replace(reward=ep.reward + 100.0)
    buf = buffer_add(buf, marked)  # wraps: slots 3, 0, 1 overwritten
    assert int(buf.size) == 4 and int(buf.insert_pos) == 2
    np.testing.assert_array_equal(buf.data.reward[:, 0], [101, 101, 1, 101])
    batch = buffer_sample(buf, jax.random.PRNGKey(1), 4)
    assert batch.reward.shape == (4, 6)
    # Without replacement (PyMARL's ReplayBuffer.sample): a full batch is every slot once.
    assert sorted(batch.reward[:, 0].tolist()) == [1.0, 101.0, 101.0, 101.0]


def test_sampling_only_from_filled_slots():
    ep = rollout(CountdownEnv(), n_envs=2)
    buf = buffer_add(buffer_init(jax.tree.map(lambda x: x[0], ep), capacity=50), ep)
    batch = buffer_sample(buf, jax.random.PRNGKey(0), 20)
    assert np.all(batch.mask[:, 0])  # empty slots have mask 0 everywhere


def test_sampling_is_a_uniform_subset_without_replacement():
    """Each draw holds distinct filled slots, and every slot is drawn k/size of the time, as
    ``np.random.choice(size, k, replace=False)`` (PyMARL episode_buffer.py line 240)."""
    ep = rollout(CountdownEnv(), n_envs=1)
    buf = buffer_init(jax.tree.map(lambda x: x[0], ep), capacity=12)
    for k in range(10):  # slots 0..9 filled, slot j holding reward 1 + j at step 0
        buf = buffer_add(buf, ep.replace(reward=ep.reward + k))
    draws = jax.vmap(lambda key: buffer_sample(buf, key, 4).reward[:, 0])(
        jax.random.split(jax.random.PRNGKey(3), 4000)
    )
    draws = np.asarray(draws)
    assert all(len(set(row)) == 4 for row in draws)  # distinct within a batch
    assert set(np.unique(draws)) == {1.0 + k for k in range(10)}  # only the filled slots
    freq = np.array([(draws == 1.0 + k).sum() for k in range(10)]) / draws.size
    np.testing.assert_allclose(freq, 0.1, atol=0.012)  # 4 sd of a binomial over 16000 picks


def test_time_major_swaps_step_axes_only():
    ep = rollout(CountdownEnv(), n_envs=3)
    tm = time_major(ep)
    assert tm.obs.shape == (7, 3, 2, 3) and tm.reward.shape == (6, 3) and tm.won.shape == (3,)


@pytest.mark.parametrize("terminate_at, expect_bootstrap", [(3, False), (None, True)])
def test_targets_do_not_bootstrap_across_termination(terminate_at, expect_bootstrap):
    """The last real step bootstraps from V(s_T) after truncation, never after termination."""
    from ignt_jax.nn.targets import td_lambda_targets

    env = CountdownEnv(max_steps=6 if terminate_at else 4, terminate_at=terminate_at)
    tm = time_major(rollout(env, n_envs=1))
    next_values = jnp.full(tm.reward.shape, 5.0)
    for lam in (0.0, 0.7):
        y = td_lambda_targets(tm.reward, tm.terminated, tm.mask, next_values, 0.9, lam)
        last = int(np.sum(tm.mask)) - 1
        expected = 1.0 + (0.9 * 5.0 if expect_bootstrap else 0.0)
        np.testing.assert_allclose(y[last, 0], expected, rtol=1e-6)


def test_time_outs_terminal_marks_every_episode_end():
    """``timeout_terminal``: the last real step of each episode is terminal (SMAC with
    continuing_episode=False and PyMARL's runner), a terminated episode stays as it was."""
    from ignt_jax.training.buffer import time_outs_terminal

    mask = jnp.array([[1, 1, 1, 1], [1, 1, 0, 0]], bool)
    terminated = jnp.array([[0, 0, 0, 0], [0, 1, 0, 0]], bool)
    ep = rollout(CountdownEnv(), n_envs=2)
    ep = ep.replace(mask=mask, terminated=terminated)
    out = time_outs_terminal(ep)
    np.testing.assert_array_equal(out.terminated, [[0, 0, 0, 1], [0, 1, 0, 0]])
