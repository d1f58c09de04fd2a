"""experiments/analysis/action_gap.py: a run's replay read from its checkpoint a window at a
time, and the spread of its critic's action values."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from experiments.analysis import action_gap, survival
from ignt_jax.algos import mac
from ignt_jax.algos.common import episode_inputs
from ignt_jax.cli import run
from ignt_jax.config import Config
from ignt_jax.io.checkpoint import latest_checkpoint, save_checkpoint
from ignt_jax.nn.networks import unroll
from ignt_jax.training.loop import make_train, seed_keys, vmap_seeds
from ignt_jax.training.train_state import restore_train_state

# The matrix game: one-step episodes of 2 agents with 3 actions, all available.
SMALL = dict(
    env="games:matrix",
    n_envs=4,
    batch_size=4,
    buffer_size=1000,
    total_steps=24,
    eval_interval=8,
    eval_episodes=1,
    hidden_dim=8,
    transform_hidden=8,
    seeds=2,
)


@pytest.fixture(scope="module")
def vdn_mac_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "vdn_mac"
    run(Config(algo="vdn_mac", **SMALL), out, quiet=True)
    return out


def full_carry(run_dir):
    config = Config.from_dict(json.loads((run_dir / "config.json").read_text()))
    init, _, _ = make_train(config)
    target = jax.jit(vmap_seeds(init))(seed_keys(config))
    _, path = latest_checkpoint(run_dir / "checkpoints")
    return config, restore_train_state(path, target)


@pytest.mark.parametrize("wrapped", [False, True])
def test_the_replay_window_is_each_seeds_newest_slots_in_order(vdn_mac_run, tmp_path, wrapped):
    config, full = full_carry(vdn_mac_run)
    filled = int(np.max(full.buffer.size))
    assert 3 < filled < config.buffer_size
    run_dir, want = vdn_mac_run, np.arange(filled - 3, filled)
    if wrapped:  # the same replay seen as full, each seed's next insert at a different slot
        ends = np.array([2, 5])
        wrapped_carry = full.replace(
            buffer=full.buffer.replace(
                insert_pos=jnp.asarray(ends, jnp.int32),
                size=jnp.full((2,), filled, jnp.int32),
            )
        )
        run_dir = tmp_path / "wrapped"
        (run_dir / "checkpoints").mkdir(parents=True)
        (run_dir / "config.json").write_text(
            json.dumps(config.replace(buffer_size=filled).to_dict())
        )
        cut = jax.tree.map(lambda x: np.asarray(x)[:, :filled], wrapped_carry.buffer.data)
        save_checkpoint(
            run_dir / "checkpoints",
            1,
            wrapped_carry.replace(buffer=wrapped_carry.buffer.replace(data=cut)),
            {"buffer_filled": filled},
        )
        want = (ends[:, None] - 3 + np.arange(3)) % filled  # [S, 3], oldest first
    want = np.broadcast_to(want, (2, 3))
    _, _, windowed = action_gap.load_recent(run_dir, episodes=3)
    got, stored = windowed.buffer.data, full.buffer.data
    for s in range(2):
        np.testing.assert_array_equal(got.reward[s], np.asarray(stored.reward)[s, want[s]])
        np.testing.assert_array_equal(got.actions[s], np.asarray(stored.actions)[s, want[s]])
    # The learner comes back whole.
    for a, b in zip(jax.tree.leaves(windowed.learner.params), jax.tree.leaves(full.learner.params)):
        np.testing.assert_array_equal(a, b)


def test_vdn_macs_gap_is_the_spread_of_each_agents_own_utility(vdn_mac_run):
    # With VDN's sum, an agent's alternatives change Q_jt by its own utility alone, so the
    # gap is max_a - min_a of Q_i(z_i, e_a), computed here straight from the utility network.
    config, full = full_carry(vdn_mac_run)
    filled = int(np.max(full.buffer.size))
    report = action_gap.report(vdn_mac_run, episodes=filled)
    env = envs.make(config.env)
    nets = mac.make_nets(config, env)
    data = jax.tree.map(lambda x: np.asarray(x)[:, :filled], full.buffer.data)
    for s in range(config.seeds):
        ep = action_gap.seed_batch(data, s)
        critic = jax.tree.map(lambda x, s=s: x[s, 0], full.learner.params["critic"])
        h0 = jnp.zeros((ep.reward.shape[1], env.num_agents, config.hidden_dim))
        feats, _ = unroll(nets.encoder, critic["encoder"], episode_inputs(ep), h0)
        own = jnp.stack(
            [
                nets.utility.apply(critic["utility"], feats[:-1], jax.nn.one_hot(a, env.n_actions))
                for a in range(env.n_actions)
            ],
            axis=-1,
        )  # [T, B, N, A]
        want = float(jnp.mean(jnp.max(own, -1) - jnp.min(own, -1)))
        assert report["gap"][s] == pytest.approx(want, rel=1e-4, abs=1e-6)
        # Which action is the critic's best, and which the policy's mode, at each agent-step
        # (every step is real and every action available in the matrix game).
        actor = jax.tree.map(lambda x, s=s: x[s], full.learner.params["actor"])
        logits, _ = unroll(nets.actor, actor, episode_inputs(ep)[:-1], h0)
        for key, values in (("best_share", own), ("mode_share", logits)):
            best = np.asarray(jnp.argmax(values, -1)).ravel()
            want = np.bincount(best, minlength=env.n_actions) / best.size
            np.testing.assert_allclose(report[key][s], want, atol=1e-6)
        assert 0.0 <= report["argmax_agreement"][s] <= 1.0
        assert report["entropy"][s] <= np.log(env.n_actions) + 1e-6


def test_survival_averages_what_came_after_each_action_on_a_hand_made_episode():
    # One episode of 3 real steps and a padded fourth; 2 agents, actions 0 no-op, 1 stop, 2
    # act. Agent 1 dies after step 0 (only the no-op left), so 2, 1, 1 agents live.
    avail = np.ones((1, 4, 2, 3), bool)
    avail[0, 1:, 1, 1:] = False
    mask = np.array([[True, True, True, False]])
    reward = np.array([[1.0, 0.0, 2.0, 5.0]])  # the padded 5 must not count
    actions = np.array([[[2, 2], [1, 0], [2, 0], [0, 0]]])
    got = survival.by_action(reward, mask, actions, avail, gamma=0.5)
    # reward to go 1 + 0.25 * 2, 0.5 * 2, 2; live agents to go 2 + 0.5 + 0.25, 1 + 0.5, 1
    assert got["reward_per_step"] == pytest.approx(1.0)
    assert got["live_agents_per_step"] == pytest.approx(4 / 3)
    assert got["share"] == pytest.approx([0.0, 0.25, 0.75])
    assert got["reward_to_go"][0] is None and got["live_steps_to_go"][0] is None
    assert got["reward_to_go"][1:] == pytest.approx([1.0, (1.5 + 1.5 + 2.0) / 3])
    assert got["live_steps_to_go"][1:] == pytest.approx([1.5, (2.75 + 2.75 + 1.0) / 3])


def test_survival_refuses_episodes_without_a_choice_of_action():
    # Continuous actions have one availability column: no agent-step has a choice.
    avail = np.ones((1, 2, 2, 1), bool)
    with pytest.raises(ValueError, match="discrete actions only"):
        survival.by_action(np.ones((1, 2)), np.ones((1, 2), bool), np.zeros((1, 2, 2)), avail, 0.9)


def test_survival_on_the_matrix_game_is_each_actions_mean_payoff(vdn_mac_run, capsys):
    # One-step episodes: both agents live at the only step, so 2 live agents to go after every
    # action, and the reward to go is the payoff of the episodes in which the action was taken.
    config, full = full_carry(vdn_mac_run)
    filled = int(np.max(full.buffer.size))
    survival.main([str(vdn_mac_run), "--episodes", str(filled)])
    report = json.loads(capsys.readouterr().out)
    data = full.buffer.data
    for s in range(config.seeds):
        reward = np.asarray(data.reward)[s, :filled, 0]
        actions = np.asarray(data.actions)[s, :filled, 0]  # [K, N]
        for a in range(3):
            taken = actions == a
            assert report["share"][s][a] == pytest.approx(taken.mean(), abs=1e-4)
            if taken.any():
                want = np.broadcast_to(reward[:, None], taken.shape)[taken].mean()
                assert report["reward_to_go"][s][a] == pytest.approx(want, abs=1e-4)
                assert report["live_steps_to_go"][s][a] == pytest.approx(2.0)
