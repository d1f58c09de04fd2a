"""Algorithm losses on replayed batches: padded steps must not matter."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ignt_jax.config import Config
from ignt_jax.training.loop import bucket_lengths, length_bucketed, vmap_seeds
from tests.inline_envs import SMALL_NETS, CountdownEnv, learner_and_batch

SMALL = SMALL_NETS


def corrupt_padding(episodes):
    """Change everything a padded step holds (mask False): obs, state, rewards, actions."""
    pad_steps = ~episodes.mask  # [B, T]
    # obs[k] is padding when step k-1 is: obs[L] after the last real step is the final one.
    pad_obs = jnp.concatenate([jnp.zeros_like(pad_steps[:, :1]), pad_steps], axis=1)
    noise = lambda x, m: jnp.where(m.reshape(m.shape + (1,) * (x.ndim - m.ndim)), x + 7.0, x)  # noqa: E731
    return episodes.replace(
        obs=noise(episodes.obs, pad_obs),
        reward=jnp.where(pad_steps, 123.0, episodes.reward),
        actions=jnp.where(pad_steps[..., None], 1, episodes.actions),
        action_inputs=jnp.where(pad_steps[..., None, None], 0.5, episodes.action_inputs),
    )


@pytest.mark.parametrize(
    "algo",
    ["qtran", "fop", "qtran_ignt"]
    + [pytest.param(a, marks=pytest.mark.slow) for a in ("vdn", "qmix", "vdn_ignt", "fop_ignt")],
)
def test_losses_ignore_padded_steps(algo):
    env = CountdownEnv(max_steps=6, terminate_at=3)  # steps 3..5 are padding
    algo_fns, learner, episodes = learner_and_batch(Config(algo=algo, env="inline", **SMALL), env)
    assert not bool(episodes.mask[:, 3:].any())
    update = jax.jit(algo_fns.update)
    _, clean = update(learner, episodes, jax.random.PRNGKey(2), jnp.int32(0))
    _, dirty = update(learner, corrupt_padding(episodes), jax.random.PRNGKey(2), jnp.int32(0))
    for name in clean:
        np.testing.assert_allclose(clean[name], dirty[name], rtol=1e-5, atol=1e-6, err_msg=name)


@pytest.mark.parametrize(
    "algo",
    ["qmix", "fop", "qtran_ignt"]
    + [pytest.param(a, marks=pytest.mark.slow) for a in ("vdn", "qtran", "vdn_ignt", "fop_ignt")],
)
def test_update_on_a_cut_batch_equals_the_full_batch(algo):
    """``length_buckets``: an update on the batch cut to a length that holds every episode
    takes the same gradient step as on the whole episode limit (the random draws of the
    actor-critics included: they are drawn time-major, so a shorter batch draws their prefix)."""
    env = CountdownEnv(max_steps=6, terminate_at=3)
    algo_fns, learner, episodes = learner_and_batch(Config(algo=algo, env="inline", **SMALL), env)
    bucketed = length_bucketed(algo_fns.update, bucket_lengths(env.max_steps, 3))  # 2, 4, 6
    key, t_env = jax.random.PRNGKey(2), jnp.int32(0)
    full_learner, full = jax.jit(algo_fns.update)(learner, episodes, key, t_env)
    cut_learner, cut = jax.jit(bucketed)(learner, episodes, key, t_env)
    for name in full:
        np.testing.assert_allclose(full[name], cut[name], rtol=2e-5, atol=1e-6, err_msg=name)
    for a, b in zip(jax.tree.leaves(full_learner), jax.tree.leaves(cut_learner), strict=True):
        np.testing.assert_allclose(a, b, rtol=2e-5, atol=1e-6)


def test_length_buckets_pick_the_shortest_length_holding_the_longest_episode():
    def probe(learner, batch, key, t_env):  # reports the length it was given
        return learner, {"length": jnp.float32(batch.mask.shape[1])}

    env = CountdownEnv(max_steps=6, terminate_at=None)
    _, _, episodes = learner_and_batch(Config(algo="vdn", env="inline", **SMALL), env)
    assert bucket_lengths(6, 3) == (2, 4, 6) and bucket_lengths(25, 4) == (7, 13, 19, 25)
    bucketed = length_bucketed(probe, bucket_lengths(6, 3))
    seed_batches = jax.tree.map(lambda x: jnp.stack([x, x]), episodes)
    # Seed 0's longest episode has 3 steps, seed 1's has 5 (every episode otherwise full).
    lengths = jnp.array([3, 5])[:, None, None]
    seed_batches = seed_batches.replace(mask=jnp.arange(6)[None, None, :] < lengths)
    one_seed = jax.tree.map(lambda x: x[0], seed_batches)
    args = (None, jax.random.PRNGKey(0), jnp.int32(0))
    assert float(jax.jit(bucketed)(None, one_seed, *args[1:])[1]["length"]) == 4
    run = lambda vmap: jax.jit(vmap(lambda b: bucketed(None, b, *args[1:])[1]))  # noqa: E731
    # Under vmap_seeds every seed takes the longest seed's length; a plain vmap lets each
    # seed pick its own (and computes every branch).
    np.testing.assert_array_equal(run(vmap_seeds)(seed_batches)["length"], [6, 6])
    np.testing.assert_array_equal(run(jax.vmap)(seed_batches)["length"], [4, 6])


def test_a_vmap_seeds_sweep_branches_on_the_shared_length():
    """Under ``vmap_seeds`` the training step keeps the length choice a conditional (only the
    chosen length is computed); a batched choice would become a select of every branch."""
    from ignt_jax.training.loop import make_train, seed_keys

    def conditionals(length_buckets):
        config = Config(
            algo="vdn", env="inline", seeds=2, n_envs=2, batch_size=2, buffer_size=4,
            eval_interval=12, eval_episodes=1, length_buckets=length_buckets, **SMALL,
        )  # fmt: skip
        init, step, _ = make_train(config, CountdownEnv(max_steps=6, terminate_at=3))
        carry = jax.eval_shape(vmap_seeds(init), seed_keys(config))
        return str(jax.make_jaxpr(vmap_seeds(step))(carry)).count("branches=(")

    # The replay-ready cond is batched (a select); the greedy test's, on "some seed is due",
    # is shared by the seeds and stays a branch (tests/test_eval_schedule.py).
    assert conditionals(1) == 1
    assert conditionals(3) == 2
