"""``execute: transformed``: training rollouts execute the transformed joint action F(u).

The default (``decentralised``) has each agent execute its own action. Under ``transformed``
the env receives ``F(u)`` (squashed as ``u`` would be), the replay still records each agent's
own ``u``, and evaluation reports both executions.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from ignt_jax.algos import make_algorithm
from ignt_jax.config import Config, ConfigError
from ignt_jax.training.loop import make_train
from ignt_jax.training.rollout import run_episodes, to_env_actions
from tests.inline_envs import SMALL_NETS

GAME = "games:differential"


def config(algo: str, execute: str, **overrides) -> Config:
    values = dict(
        algo=algo,
        env=GAME,
        execute=execute,
        n_envs=8,
        batch_size=8,
        buffer_size=64,
        eval_interval=16,
        eval_episodes=8,
        **SMALL_NETS,
    )
    return Config(**(values | overrides))


def perturbed(params, key, scale=0.5):
    """Parameters with noise added everywhere (IGNT starts as the identity)."""
    leaves, tree = jax.tree.flatten(params)
    keys = jax.random.split(key, len(leaves))
    return jax.tree.unflatten(
        tree, [x + scale * jax.random.normal(k, x.shape) for x, k in zip(leaves, keys)]
    )


def test_value_based_and_discrete_runs_reject_transformed_execution():
    with pytest.raises(ConfigError, match=r"'execute'.*'decentralised' for 'qmix'"):
        Config(algo="qmix", execute="transformed")
    with pytest.raises(ConfigError, match=r"'execute'.*discrete env cannot execute"):
        make_train(Config(algo="vdn_ignt", env="games:matrix", execute="transformed"))


def test_rollout_executes_the_transformed_joint_action():
    env = envs.make(GAME)
    algo = make_algorithm(config("vdn_ignt", "transformed"), env)
    params = perturbed(jax.jit(algo.init)(jax.random.PRNGKey(0)).params, jax.random.PRNGKey(1))

    def run(execute):
        return jax.jit(
            lambda p: run_episodes(
                env,
                algo.act,
                algo.init_hidden,
                p,
                jax.random.PRNGKey(2),
                64,
                jnp.int32(0),
                True,
                execute,
            )
        )(params)

    own, transformed = run(None), run(algo.transformed_execution)
    # Same keys: the agents chose the same actions, and the replay records them either way.
    np.testing.assert_array_equal(own.actions, transformed.actions)
    np.testing.assert_array_equal(own.action_inputs, transformed.action_inputs)
    u = own.actions[:, 0]  # [B, N, 1] pre-squash samples
    state = own.state[:, 0]
    u_tilde = algo.transformed_execution(params, state, u)
    assert float(jnp.max(jnp.abs(u_tilde - u))) > 0.1  # F is not the identity here
    executed = jax.vmap(lambda a: to_env_actions(env, a)[0])
    np.testing.assert_allclose(
        transformed.reward[:, 0], env.reward_fn(executed(u_tilde)), rtol=1e-5, atol=1e-5
    )
    np.testing.assert_allclose(own.reward[:, 0], env.reward_fn(executed(u)), rtol=1e-5, atol=1e-5)
    assert float(jnp.max(jnp.abs(transformed.reward - own.reward))) > 1e-3


def test_without_a_transform_both_executions_train_identically():
    """``vdn_mac``'s F is the identity: ``transformed`` must change nothing but add the second
    evaluation, equal to the first."""
    runs = {}
    for execute in ("decentralised", "transformed"):
        init, step, _ = make_train(config("vdn_mac", execute))
        carry = init(jax.random.PRNGKey(0))
        step = jax.jit(step)
        for _ in range(3):
            carry, metrics = step(carry)
        runs[execute] = jax.device_get(metrics)
    own, transformed = runs["decentralised"], runs["transformed"]
    assert "eval_return_transformed" not in own
    assert float(own["learned"]) == 1.0  # updates did happen
    for name, value in own.items():
        np.testing.assert_array_equal(transformed[name], value, err_msg=name)
    assert transformed["eval_return_transformed"] == transformed["eval_return"]
    assert transformed["eval_win_rate_transformed"] == transformed["eval_win_rate"]


def test_transformed_training_runs_on_continuous_mpe_and_logs_both_evaluations():
    cfg = config(
        "vdn_ignt",
        "transformed",
        env="mpe:cooperative_navigation",
        env_params={"continuous_actions": True},
        eval_interval=8 * 25,
        eval_episodes=4,
    )
    init, step, _ = make_train(cfg)
    carry, metrics = jax.jit(step)(init(jax.random.PRNGKey(0)))
    assert {"eval_return", "eval_return_transformed"} <= set(metrics)
    assert all(np.isfinite(float(v)) for v in metrics.values())
    assert int(carry.nan_update) == -1
