"""experiments/analysis/retreat.py: scripted team policies' episodes and their figures."""

import json
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.smac import evaluate, focus_fire_policy
from envs.smac.policies import play
from experiments.analysis import retreat


def test_summarise_discounts_live_agents_and_reward_by_hand():
    steps = {
        "reward": np.array([[1.0, 0.0, 2.0, 0.0]]),
        "live": np.array([[3, 2, 1, 0]]),
        "real": np.array([[True, True, True, False]]),
        "won": np.array([True]),
    }
    out = retreat.summarise(steps, gamma=0.5)
    assert out["length"] == [3.0, 0.0]
    assert out["return"] == [3.0, 0.0]
    assert out["discounted_return"] == [1.0 + 0.25 * 2.0, 0.0]
    assert out["live_agent_steps"] == [3.0 + 0.5 * 2 + 0.25 * 1, 0.0]
    assert out["won"] == [1.0, 0.0]


def test_move_policy_moves_while_it_can_else_stops_and_dead_agents_no_op():
    # three agents: west available; west not (at the edge); dead (only the no-op)
    avail = jnp.array([[0, 1, 1, 1, 1, 1, 0], [0, 1, 1, 1, 1, 0, 1], [1, 0, 0, 0, 0, 0, 0]], bool)
    env = SimpleNamespace(avail_actions=lambda state: avail)
    west = retreat.move_policy(retreat.MOVES["west"])
    np.testing.assert_array_equal(west(env, None, jax.random.PRNGKey(0)), [5, 1, 0])
    drawn = jax.vmap(lambda k: retreat.uniform_policy(env, None, k))(
        jax.random.split(jax.random.PRNGKey(0), 2000)
    )
    assert bool(jnp.all(jnp.take_along_axis(avail[None], drawn[..., None], -1)))
    # the first agent's five actions are drawn about equally often
    counts = np.bincount(np.asarray(drawn[:, 0]), minlength=7)[1:6]
    assert counts.min() > 340 and counts.max() < 460


def test_play_matches_an_episode_stepped_by_hand_and_evaluate_sums_it():
    env = envs.make("smac:8m")
    key = jax.random.PRNGKey(3)
    steps = jax.jit(lambda k: play(env, retreat.POLICIES["focus"], k, 2))(key)
    # The first episode stepped one env step at a time in Python, with the keys play draws:
    # one per episode from `key`, one per step from the episode's.
    episode_key = jax.random.split(key, 2)[0]
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    _, state = reset(episode_key)
    rewards, live, won = [], [], False
    for k in jax.random.split(episode_key, env.max_steps):
        live.append(int(jnp.sum(state.world.alive[: env.num_agents])))
        _, state, reward, done, info = step(k, state, focus_fire_policy(env, state))
        rewards.append(float(reward))
        if bool(done):
            won = bool(info["won"])
            break
    length = len(rewards)
    assert 0 < length < env.max_steps  # the battle ends before the limit
    np.testing.assert_array_equal(steps["real"][0], np.arange(env.max_steps) < length)
    np.testing.assert_allclose(steps["reward"][0, :length], rewards, rtol=1e-6)
    np.testing.assert_array_equal(steps["live"][0, :length], live)
    assert bool(steps["won"][0]) == won
    # after the episode is over its steps count nothing
    assert not np.any(steps["reward"][0, length:]) and not np.any(steps["live"][0, length:])
    # evaluate (the deterministic policy's returns, wins and lengths) sums play's steps
    ref = jax.jit(lambda k: evaluate(env, focus_fire_policy, k, 2))(key)
    np.testing.assert_array_equal(ref["length"], steps["real"].sum(-1))
    np.testing.assert_array_equal(ref["won"], steps["won"])
    np.testing.assert_allclose(ref["return"], steps["reward"].sum(-1), rtol=1e-6)


def test_moving_west_outlives_moving_east_on_mmm2(capsys):
    """The finding RESULTS cites: the enemy attack-moves to the allies' spawn point, so a
    team that keeps moving west, away from it, lives several times longer than one that
    moves east into it, and deals no damage."""
    retreat.main(["--env", "smac:MMM2", "--episodes", "2", "--policies", "east", "west"])
    rows = {r["policy"]: r for r in map(json.loads, capsys.readouterr().out.splitlines())}
    assert rows["west"]["length"][0] > 4 * rows["east"]["length"][0]
    assert rows["west"]["live_agent_steps"][0] > 4 * rows["east"]["live_agent_steps"][0]
    assert rows["west"]["return"][0] == 0.0


def test_main_rejects_a_map_that_is_not_smac():
    with pytest.raises(SystemExit):
        retreat.main(["--env", "mpe:cooperative_navigation"])
