"""Saved policies (``ignt_jax.policy``): what the file holds, loading, and greedy acting."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import serialization

import envs
from ignt_jax.algos import make_algorithm
from ignt_jax.config import Config
from ignt_jax.nn.networks import RecurrentAgent, agent_inputs
from ignt_jax.policy import (
    last_action_inputs,
    list_policies,
    load_policy,
    policy_path,
    save_policy,
)
from ignt_jax.training.loop import seed_keys
from ignt_jax.training.rollout import to_env_actions


def fresh_params(config: Config):
    """Freshly initialised learner params of every seed, ``[S, ...]`` leaves."""
    env = envs.make(config.env, **config.env_params)
    return jax.vmap(make_algorithm(config, env).init)(seed_keys(config)).params


@pytest.fixture(scope="module")
def vdn_run(tmp_path_factory):
    config = Config(algo="vdn", env="mpe:simple_spread", seeds=2, hidden_dim=8)
    params = fresh_params(config)
    run_dir = tmp_path_factory.mktemp("vdn_run")
    for steps in (0, 500, 1000):
        save_policy(run_dir, steps, config, params)
    return config, params, run_dir


def test_file_holds_only_the_acting_params_of_every_seed(vdn_run):
    _, params, run_dir = vdn_run
    path = policy_path(run_dir, 1000)
    assert path.name == "policy_000001000.msgpack"
    assert not list(path.parent.glob("*.tmp"))  # the atomic write left no temp file
    payload = serialization.msgpack_restore(path.read_bytes())
    assert payload["env"] == "mpe:simple_spread" and payload["env_steps"] == 1000
    assert set(payload["params"]) == {"agent"}  # no mixer, targets or optimiser state
    saved = jax.tree.leaves(payload["params"]["agent"])
    expected = jax.tree.leaves(params["agent"])
    assert len(saved) == len(expected)
    for a, b in zip(saved, expected):
        np.testing.assert_array_equal(a, np.asarray(b))  # leading seed axis [2, ...] kept


def test_latest_by_default_a_chosen_step_and_a_named_error(vdn_run):
    config, params, run_dir = vdn_run
    assert [s for s, _ in list_policies(run_dir)] == [0, 500, 1000]
    assert load_policy(run_dir).env_steps == 1000
    second = load_policy(run_dir, step=500, seed_index=1)
    assert second.env_steps == 500 and second.seed == config.seed + 1 and second.n_seeds == 2
    for a, b in zip(jax.tree.leaves(second.params["agent"]), jax.tree.leaves(params["agent"])):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b)[1])
    assert second.config == config
    with pytest.raises(FileNotFoundError, match="saved steps: 0, 500, 1000"):
        load_policy(run_dir, step=7)
    with pytest.raises(IndexError, match="2 seed"):
        load_policy(run_dir, seed_index=2)


def test_greedy_value_policy_is_the_masked_argmax_of_its_q_values(vdn_run):
    config, params, run_dir = vdn_run
    policy = load_policy(run_dir, seed_index=1)
    env = policy.env
    obs, _ = env.reset(jax.random.PRNGKey(3))
    avail = np.ones((env.num_agents, env.n_actions), bool)
    avail[:, 0] = False  # mask "no-op": the argmax must skip it
    agent = RecurrentAgent(config.hidden_dim, env.n_actions)
    seed_params = jax.tree.map(lambda x: x[1], params["agent"])
    hidden = policy.reset()
    assert hidden.shape == (env.num_agents, config.hidden_dim)
    last = None
    for _ in range(3):  # three steps: the recurrent state and last actions are carried
        last_in = np.zeros((env.num_agents, env.n_actions), np.float32)
        if last is not None:
            last_in[np.arange(env.num_agents), np.asarray(last)] = 1.0
        h_ref, q = agent.apply(seed_params, hidden, agent_inputs(obs, jnp.asarray(last_in)))
        q = np.where(avail, np.asarray(q), -np.inf)
        actions, hidden = policy.act(obs, avail, hidden, last)
        np.testing.assert_array_equal(np.asarray(actions), np.argmax(q, axis=-1))
        np.testing.assert_allclose(np.asarray(hidden), np.asarray(h_ref), atol=1e-6)
        assert not np.any(np.asarray(actions) == 0)
        last = actions


def test_batched_acting_matches_one_env_at_a_time(vdn_run):
    policy = load_policy(vdn_run[2])
    env = policy.env
    obs = jax.vmap(lambda k: env.reset(k)[0])(jax.random.split(jax.random.PRNGKey(0), 3))
    actions, hidden = policy.act(obs, None, policy.reset(3), None)
    assert actions.shape == (3, env.num_agents) and hidden.shape[0] == 3
    for b in range(3):
        one, _ = policy.act(obs[b], None, None, None)
        np.testing.assert_array_equal(np.asarray(one), np.asarray(actions[b]))


def test_actor_critic_keeps_the_actor_and_acts_on_the_action_box(tmp_path):
    config = Config(algo="vdn_ignt", env="games:differential", hidden_dim=8)
    save_policy(tmp_path, 10, config, fresh_params(config))
    payload = serialization.msgpack_restore(policy_path(tmp_path, 10).read_bytes())
    assert set(payload["params"]) == {"actor"}  # the critics and the transform are left out
    policy = load_policy(tmp_path)
    env = policy.env
    obs, _ = env.reset(jax.random.PRNGKey(0))
    actions, _ = policy.act(obs, None, None, None)
    assert actions.shape == (env.num_agents, env.action_dim)
    assert np.all(np.abs(np.asarray(actions)) <= 10.0)
    # Greedy twice from the same inputs: the same (deterministic) action.
    again, _ = policy.act(obs, None, None, None)
    np.testing.assert_array_equal(np.asarray(actions), np.asarray(again))


def test_last_action_inputs_invert_the_squash_onto_the_box():
    env = envs.make("games:differential")  # boxes [-10, 10]
    u = jnp.array([[0.3], [-1.7]])
    executed, squashed = to_env_actions(env, u)
    np.testing.assert_allclose(np.asarray(executed)[:, 0], 10.0 * np.tanh([0.3, -1.7]), rtol=1e-5)
    back = last_action_inputs(env, executed, batch=1, single=True)
    np.testing.assert_allclose(np.asarray(back[0]), np.asarray(squashed), atol=1e-6)
