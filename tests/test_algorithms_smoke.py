"""Every algorithm compiles and trains for a moment under jit with vmapped seeds.

A smoke matrix (gymnax's reproduction-matrix idea): each algorithm on cooperative navigation,
the discrete ones on an env whose action masks matter. Learning is tested elsewhere.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ignt_jax.algos import make_algorithm
from ignt_jax.config import ALGOS, Config
from ignt_jax.training.loop import train_seeds
from ignt_jax.training.rollout import run_episodes
from tests.inline_envs import CountdownEnv

SMALL = dict(
    n_envs=2,
    batch_size=2,
    buffer_size=8,
    eval_interval=50,
    eval_episodes=2,
    total_steps=100,
    hidden_dim=16,
    transform_hidden=16,
    mixing_embed_dim=8,
    hypernet_embed=16,
    qtran_hidden=16,
    seeds=2,
)


def train_two_chunks(config: Config, env=None) -> dict:
    return train_seeds(config, env, n_chunks=2)[1][-1]


def check_metrics(metrics: dict) -> None:
    assert metrics["eval_return"].shape == (2,)
    assert np.all(metrics["updates"] > 0)  # learning happened in the second chunk
    for name in ("loss", "eval_return", "train_return"):
        assert np.all(np.isfinite(metrics[name])), name
    assert np.all(metrics["nan_update"] == -1)
    if "log_det_abs" in metrics:  # IGNT-MAC: the transform's log-determinant is 0 (Eq. 12)
        assert np.all(metrics["log_det_abs"] < 1e-4)


# qmix_mac, qtran_mac and fop_mac differ from their *_ignt forms only by the identity transform
# (which vdn_mac covers): slow.
@pytest.mark.parametrize(
    "algo",
    [
        pytest.param(a, marks=pytest.mark.slow) if a in ("qmix_mac", "qtran_mac", "fop_mac") else a
        for a in ALGOS
    ],
)
def test_every_algorithm_trains_on_cooperative_navigation(algo):
    check_metrics(train_two_chunks(Config(algo=algo, env="mpe:cooperative_navigation", **SMALL)))


# The default run covers a representative subset; the rest of the matrix is marked slow.
DEFAULT_SUBSET = ("qmix", "fop", "qtran_ignt")
SUBSET_THEN_SLOW = [
    a if a in DEFAULT_SUBSET else pytest.param(a, marks=pytest.mark.slow) for a in ALGOS
]


@pytest.mark.parametrize("algo", SUBSET_THEN_SLOW)
def test_predator_prey(algo):
    check_metrics(train_two_chunks(Config(algo=algo, env="mpe:predator_prey", **SMALL)))


@pytest.mark.parametrize("algo", SUBSET_THEN_SLOW)
def test_training_on_a_masked_env_never_takes_unavailable_actions(algo):
    """Action 2 of the inline env is never available: neither the training rollouts (the
    replay) nor greedy evaluation may take it."""
    env = CountdownEnv(max_steps=5, terminate_at=4)
    config = Config(algo=algo, env="inline", **(SMALL | {"eval_interval": 10, "total_steps": 20}))
    carry, history = train_seeds(config, env, n_chunks=2)
    check_metrics(history[-1])
    replay = carry.buffer.data
    filled = np.asarray(replay.mask)  # [seeds, capacity, T]
    assert filled.any()
    assert not np.any(np.asarray(replay.actions)[filled] == 2)
    algo_fns = make_algorithm(config, env)
    params = jax.tree.map(lambda x: x[0], carry.learner.params)
    greedy = run_episodes(
        env,
        algo_fns.act,
        algo_fns.init_hidden,
        params,
        jax.random.PRNGKey(1),
        16,
        jnp.int32(0),
        False,
    )
    assert not np.any(np.asarray(greedy.actions) == 2)
