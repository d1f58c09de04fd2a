"""``ignt_jax.evaluate``: intervals, greedy evaluation of a saved policy, PettingZoo, the CLI."""

import jax
import numpy as np
import pytest

import envs
from envs.pettingzoo import ParallelEnvAdapter
from ignt_jax.algos import make_algorithm
from ignt_jax.config import Config
from ignt_jax.evaluate import (
    evaluate_policy,
    evaluate_random,
    main,
    mean_interval,
    run_parallel_env_episode,
    wilson_interval,
)
from ignt_jax.policy import load_policy, save_policy
from ignt_jax.training.loop import seed_keys


def saved_run(tmp_path, **fields):
    """A run directory holding one policy of freshly initialised params (no training)."""
    config = Config(hidden_dim=8, **fields)
    env = envs.make(config.env, **config.env_params)
    params = jax.vmap(make_algorithm(config, env).init)(seed_keys(config)).params
    save_policy(tmp_path, 0, config, params)
    return tmp_path


@pytest.fixture(scope="module")
def spread_run(tmp_path_factory):
    return saved_run(tmp_path_factory.mktemp("spread"), algo="qmix", env="mpe:simple_spread")


def test_mean_interval_is_students_t():
    lo, hi = mean_interval([1.0, 2.0, 3.0, 4.0])
    # mean 2.5, s = sqrt(5/3), t_{0.975, 3} = 3.18245 (tables): half width 2.0542
    half = 3.182446 * np.sqrt(5 / 3) / 2
    assert lo == pytest.approx(2.5 - half, abs=1e-5) and hi == pytest.approx(2.5 + half, abs=1e-5)
    assert all(np.isnan(mean_interval([1.0])))


def test_wilson_interval_closed_forms():
    z2 = 1.959964**2
    # 0 wins: [0, z²/(n + z²)]; n/2 wins: symmetric about 1/2
    assert wilson_interval(0, 10) == pytest.approx((0.0, z2 / (10 + z2)), abs=1e-6)
    lo, hi = wilson_interval(5, 10)
    half = 1.959964 * np.sqrt(0.25 / 10 + z2 / 400) / (1 + z2 / 10)
    assert (lo, hi) == pytest.approx((0.5 - half, 0.5 + half), abs=1e-6)
    assert wilson_interval(10, 10) == pytest.approx((10 / (10 + z2), 1.0), abs=1e-6)


def test_greedy_returns_are_the_policys_episodes(spread_run):
    """Each evaluated return equals a host loop of ``Policy.act`` on the same starts (MPE's
    steps are deterministic given the actions)."""
    policy = load_policy(spread_run)
    env = policy.env
    key = jax.random.PRNGKey(4)
    result = evaluate_policy(policy, env, 3, key)
    assert result["episodes"] == 3 and len(result["returns"]) == 3
    assert result["mean_return"] == pytest.approx(np.mean(result["returns"]))
    assert result["mean_length"] == env.max_steps
    assert "win_rate" not in result  # MPE reports no wins
    lo, hi = result["return_ci95"]
    assert lo <= result["mean_return"] <= hi
    # The batch's starts: the rollout resets env b with split(split(key)[0], 3)[b].
    reset_keys = jax.random.split(jax.random.split(key)[0], 3)
    for b, reset_key in enumerate(reset_keys):
        obs, state = env.reset(reset_key)
        hidden, last, total = policy.reset(), None, 0.0
        for _ in range(env.max_steps):
            actions, hidden = policy.act(obs, env.avail_actions(state), hidden, last)
            obs, state, reward, _, _ = env.step(jax.random.PRNGKey(0), state, actions)
            total, last = total + float(reward), actions
        assert result["returns"][b] == pytest.approx(total, rel=1e-4)


def test_a_loaded_policy_drives_the_pettingzoo_adapter(spread_run):
    policy = load_policy(spread_run)
    env = policy.env
    parallel = ParallelEnvAdapter(env, seed=11)
    out = run_parallel_env_episode(policy, parallel)
    assert out["steps"] == env.max_steps and not parallel.agents  # a full episode, then done
    # The same episode stepped directly, with the adapter's keys: the same agent returns.
    key = jax.random.PRNGKey(11)
    key, reset_key = jax.random.split(key)
    obs, state = env.reset(reset_key)
    hidden, last = policy.reset(), None
    totals = np.zeros(env.num_agents)
    for _ in range(env.max_steps):
        actions, hidden = policy.act(obs, env.avail_actions(state), hidden, last)
        key, step_key = jax.random.split(key)
        obs, state, _, _, info = env.step(step_key, state, actions)
        totals += np.asarray(info["agent_rewards"])
        last = actions
    got = [out["agent_returns"][a] for a in parallel.possible_agents]
    np.testing.assert_allclose(got, totals, rtol=1e-4)


def test_smac_policy_reports_win_rate_and_respects_masks_in_pettingzoo(tmp_path):
    run = saved_run(tmp_path, algo="vdn", env="smac:3s_vs_5z")
    policy = load_policy(run)
    result = evaluate_policy(policy, policy.env, 4, jax.random.PRNGKey(0))
    assert 0 <= result["wins"] <= 4 and result["win_rate"] == result["wins"] / 4
    assert result["win_rate_ci95"] == pytest.approx(wilson_interval(result["wins"], 4))

    class Recording(ParallelEnvAdapter):
        """Checks every chosen action against the mask the agent was given."""

        def reset(self, seed=None, options=None):
            obs, self.last_infos = super().reset(seed, options)
            return obs, self.last_infos

        def step(self, actions):
            for agent, action in actions.items():
                assert self.last_infos[agent]["action_mask"][action] == 1, (agent, action)
            out = super().step(actions)
            self.last_infos = out[4]
            return out

    parallel = Recording(policy.env, seed=1)
    out = run_parallel_env_episode(policy, parallel)
    assert 1 <= out["steps"] <= policy.env.max_steps and not parallel.agents


def test_cli_prints_return_and_writes_a_gif(spread_run, tmp_path, capsys):
    gif = tmp_path / "ep.gif"
    assert main([str(spread_run), "--episodes", "2", "--gif", str(gif)]) == 0
    out = capsys.readouterr().out
    assert "2 greedy episodes: mean return" in out and "95% CI" in out
    assert gif.stat().st_size > 0


def test_cli_errors_are_one_line(tmp_path, capsys):
    assert main([str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: no saved policy under") and "\n" not in err


def test_random_policy_level_is_the_payoff_mean():
    """Uniform actions in QTRAN's matrix game: the mean of the payoff matrix, (8 - 48) / 9."""
    result = evaluate_random(envs.make("games:matrix"), 4096, jax.random.PRNGKey(0))
    lo, hi = result["return_ci95"]
    assert lo < -40 / 9 < hi and hi - lo < 0.6
    box = evaluate_random(envs.make("games:differential"), 256, jax.random.PRNGKey(1))
    assert 0.0 <= box["mean_return"] <= 10.0  # a reward of two bumps, between 0 and 10


def test_cli_json_with_the_random_reference(spread_run, capsys):
    import json

    assert main([str(spread_run), "--episodes", "4", "--random-policy", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["policy"]["episodes"] == 4 and out["random_policy"]["episodes"] == 4
    assert "returns" not in out["policy"]
